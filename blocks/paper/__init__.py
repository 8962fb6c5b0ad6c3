"""The paper's blocks (Goldman, Bajo, Simaan): hybrid force-motion control and its
projections (Eqs. 1-2, Fig. 1), the scan paths (raster and the cycloid of Eq. 3), the
discrete impedance model and its RLS estimator (Eqs. 13-15), and the blocks of cleft
following (Algorithm 2). The generic library in ``palpate.blocks`` never imports
from here.
"""

from .cleft_following import CleftMonitor, ForceCorrector, LeastConstraint, TargetRamp
from .estimation import ImpedanceEstimator
from .hybrid import FORCE_KI, FORCE_KP, FORCE_KV, HybridForceMotion
from .impedance import ImpedanceModel
from .paths import CycloidPath, RasterPath, plane_area
from .projections import constraint_projection, motion_projection, surface_bases, tangent_frame

__all__ = [
    "HybridForceMotion", "FORCE_KP", "FORCE_KI", "FORCE_KV",
    "constraint_projection", "motion_projection", "tangent_frame", "surface_bases",
    "RasterPath", "CycloidPath", "plane_area",
    "ImpedanceModel", "ImpedanceEstimator",
    "LeastConstraint", "ForceCorrector", "CleftMonitor", "TargetRamp",
]
