"""The paper's assembled experiments.

Shape scanning (Sec. 4.2, 5.1) with its surface fit; palpation of one point
and the kernel search of stiffness (Sec. 4.3.2, 5.2, Algorithm 1) with the
Fig. 6 and Fig. 11 studies; the stability of the hybrid controller's force
loop against the environment's stiffness; following a cleft by the
predictor-corrector of Algorithm 2 (Sec. 4.4, 5.3); and :func:`explore`, the
whole system on an unknown organ (shape, then stiffness on the estimated
surface, then the features found), scored separately by :func:`score_exploration`.

No function shares its module's name (the kernel search is in ``kernel``, the active search in
``active``, the reproduction runner in ``runner``), so the main functions import from the package:
``from palpate.diagrams.exploration import kernel_search, active_search, explore, palpate, follow_cleft``.

Every name here loads its submodule on first use, so importing the package (as the
``palpate`` command does) imports no numba, scipy or matplotlib.
"""

from palpate.diagrams.lazy import lazy_exports as _lazy_exports

_WHERE = {  # public name -> the submodule that defines it (names load on first use; edit this table
            # when a name moves)
    "CleftFollower": ".cleft", "CleftResult": ".cleft", "CleftSettings": ".cleft",
    "follow_cleft": ".cleft", "follow_cleft_model": ".cleft",
    "ExplorationResult": ".pipeline", "ExplorationScore": ".pipeline", "ExploreSettings": ".pipeline",
    "Feature": ".pipeline", "PalpationRecord": ".pipeline", "SurfaceEstimate": ".pipeline",
    "explore": ".pipeline", "explore_phantom": ".pipeline", "score_exploration": ".pipeline",
    "sensed_eps": ".pipeline", "sensed_force": ".pipeline", "sensed_steps": ".pipeline",
    "plot_exploration": ".experiments.explore",
    "FAST_FORCE_KI": ".force_stability", "FAST_FORCE_KP": ".force_stability", "FORCE_KI": ".force_stability",
    "FORCE_KP": ".force_stability", "NORMAL_DAMPING": ".force_stability", "critical_stiffness": ".force_stability",
    "force_controller": ".force_stability", "margin_sweep": ".force_stability",
    "KernelSearchResult": ".kernel", "fig6_study": ".kernel", "plot_fig6": ".kernel",
    "plot_kernel_search": ".kernel", "random_criterion_field": ".kernel",
    "ratio_gradients": ".kernel", "stiffness_volume": ".kernel", "kernel_search": ".kernel",
    "active_search": ".active",
    "PalpationResult": ".palpation", "PalpationSettings": ".palpation", "Palpator": ".palpation",
    "local_frame": ".palpation", "palpate": ".palpation", "palpation_diagram": ".palpation",
    "palpation_machine": ".palpation",
    "ShapeScanResult": ".shape", "direction_asymmetry": ".shape", "pattern_study": ".shape",
    "shape_diagram": ".shape", "shape_scan": ".shape",
    "fig11_study": ".stiffness_map", "phantom_field": ".stiffness_map", "phantom_tissue": ".stiffness_map",
    "plot_fig11": ".stiffness_map", "run_stiffness_map": ".stiffness_map", "segment": ".stiffness_map",
    "two_means_threshold": ".stiffness_map",
    "gridfit": ".surface_fit",
}

__all__ = [
    "shape_scan", "shape_diagram", "ShapeScanResult", "pattern_study", "direction_asymmetry", "gridfit",
    "palpate", "Palpator", "PalpationResult", "PalpationSettings", "palpation_machine", "palpation_diagram",
    "local_frame",
    "KernelSearchResult", "stiffness_volume", "ratio_gradients", "random_criterion_field",
    "kernel_search", "active_search", "fig6_study", "plot_fig6", "plot_kernel_search",
    "fig11_study", "run_stiffness_map", "segment", "phantom_field", "phantom_tissue", "plot_fig11",
    "two_means_threshold",
    "force_controller", "margin_sweep", "critical_stiffness",
    "FORCE_KP", "FORCE_KI", "NORMAL_DAMPING", "FAST_FORCE_KP", "FAST_FORCE_KI",
    "follow_cleft", "CleftFollower", "CleftResult", "CleftSettings", "follow_cleft_model",
    "explore", "ExploreSettings", "ExplorationResult", "ExplorationScore", "SurfaceEstimate", "Feature", "PalpationRecord",
    "score_exploration", "explore_phantom", "plot_exploration", "sensed_eps", "sensed_force", "sensed_steps",
]

__getattr__, __dir__ = _lazy_exports(globals(), _WHERE, __all__)
