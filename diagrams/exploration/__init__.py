"""The paper's assembled experiments.

Shape scanning (Sec. 4.2, 5.1) with its surface fit; palpation of one point
and the kernel search of stiffness (Sec. 4.3.2, 5.2, Algorithm 1) with the
Fig. 6 and Fig. 11 studies; the stability of the hybrid controller's force
loop against the environment's stiffness; following a cleft by the
predictor-corrector of Algorithm 2 (Sec. 4.4, 5.3); and :func:`explore`, the
whole system on an unknown organ (shape, then stiffness on the estimated
surface, then the features found), scored separately by :func:`score_exploration`.

Functions named like their module are not re-exported here, so that
``palpate.diagrams.exploration.kernel_search`` stays the module: import them from it,
``from palpate.diagrams.exploration.kernel_search import kernel_search``.
"""

from .cleft import Adhesion, CleftFollower, CleftResult, CleftSettings, follow_cleft, follow_cleft_model

from .pipeline import (
    ExplorationResult, ExplorationScore, Feature, PalpationRecord, SurfaceEstimate, explore, explore_phantom,
    plot_exploration, score_exploration, sensed_eps, sensed_force, sensed_steps,
)
from .force_loop import (
    FAST_FORCE_KI, FAST_FORCE_KP, FORCE_KI, FORCE_KP, NORMAL_DAMPING, critical_stiffness, force_controller,
    margin_sweep,
)

from .kernel_search import (
    KernelSearchResult, fig6_study, plot_fig6, plot_kernel_search, random_criterion_field,
    ratio_gradients, stiffness_volume,
)
from .palpation import (
    PalpationResult, PalpationSettings, Palpator, local_frame, palpate, palpation_diagram, palpation_machine,
)
from .shape import ShapeScanResult, direction_asymmetry, pattern_study, shape_diagram, shape_scan
from .stiffness_map import (
    fig11_study, phantom_field, phantom_tissue, plot_fig11, run_stiffness_map, segment, two_means_threshold,
)
from .surface_fit import gridfit

__all__ = [
    "shape_scan", "shape_diagram", "ShapeScanResult", "pattern_study", "direction_asymmetry", "gridfit",
    "palpate", "Palpator", "PalpationResult", "PalpationSettings", "palpation_machine", "palpation_diagram",
    "local_frame",
    "KernelSearchResult", "stiffness_volume", "ratio_gradients", "random_criterion_field",
    "fig6_study", "plot_fig6", "plot_kernel_search",
    "fig11_study", "run_stiffness_map", "segment", "phantom_field", "phantom_tissue", "plot_fig11",
    "two_means_threshold",
    "force_controller", "margin_sweep", "critical_stiffness",
    "FORCE_KP", "FORCE_KI", "NORMAL_DAMPING", "FAST_FORCE_KP", "FAST_FORCE_KI",
    "follow_cleft", "CleftFollower", "CleftResult", "CleftSettings", "Adhesion", "follow_cleft_model",
    "explore", "ExplorationResult", "ExplorationScore", "SurfaceEstimate", "Feature", "PalpationRecord",
    "score_exploration", "explore_phantom", "plot_exploration", "sensed_eps", "sensed_force", "sensed_steps",
]
