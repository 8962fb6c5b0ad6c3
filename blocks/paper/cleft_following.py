"""Blocks of the deep-feature (cleft) follower of the paper's Algorithm 2 (Sec. 4.4, 5.3).

Algorithm 2 alternates a *predictor* (a position-controlled step of length
``mu_p`` along the direction of least constraint, the right singular vector
of the smallest singular value of the locally estimated stiffness ``K``) and
a *corrector* (steps of length ``mu_c`` along the sensed force until its
magnitude falls below ``eps_f``). The numerical parts live here as small
allocation-free numba functions, each wrapped in a block; the sequencing is a
:class:`palpate.blocks.supervisory.StateMachine` built by
``palpate.diagrams.exploration.cleft``. All units SI (m, N, N/m).

The exact rules
---------------

Plane of motion. Every block takes ``plane_normal`` ``n`` (unit after
normalization) or ``None``. With a plane, motion is restricted to it (the
paper's experiments: "parallel to the surface"), with ``P = I - n n^T``.

Least constraint (:func:`least_constraint`). The right singular vectors of
``K`` restricted to the plane, ``K Q`` (``Q`` an orthonormal basis of the
plane), are the eigenvectors of ``P K^T K P``; the kernel takes the
eigen-decomposition of ``S = P K^T K P + c n n^T`` with
``c = 1 + 2 trace(K^T K)`` (so ``n`` is always the largest eigenvector and never
chosen) by the Jacobi method (:func:`sym_eig3`). Singular values are
``sqrt(max(lambda, 0))``. Reported ``singular_values`` are
``(sigma_normal, sigma_wall, sigma_least)``: ``|K n|``, then the larger and the
smaller in-plane singular value. Without a plane: the three singular values
of ``K`` in descending order, and the least one's vector is the direction.
For a symmetric ``K`` (the estimator's) these are ``|eigenvalues|`` and the
eigenvectors.

Sign rule (:func:`least_constraint`). The singular vector ``v`` is defined up
to sign; the direction is ``d = v`` if ``v . h >= 0`` else ``-v``, with ``h``
the previous predictor direction (the user's heading at the first node). So
two consecutive predictor steps never make an angle above 90 degrees: the
follower never reverses. It follows any bend whose direction changes by less
than 90 degrees between two nodes, and reverses into the old branch at a
sharper turn (the failure boundary). A tie (``|v . h| < 1e-12``) keeps the
solver's sign.

Cleft test. ``anisotropy = sigma_least / sigma_wall`` and ``wall_ratio =
sigma_wall / sigma_normal``; ``valid = 1`` iff ``anisotropy <= anisotropy_max``
and ``wall_ratio >= wall_ratio_min`` (defaults 0.8 and 0.3) and every value is
finite. In a cleft (``palpate.plants.cleft``) both walls push across it, so
``sigma_wall = 2 k_wall``, while along it they hold the probe with their shear
stiffness only as long as they stick (``2 r_s k_wall``, Mindlin's ``r_s =
2/3``) and less once they slide: ``sigma_least / sigma_wall <= 2/3``. Bulk
tissue is isotropic in the plane of its surface (anisotropy 1, ``wall_ratio``
2/3), so 0.8 separates the two with a margin for estimation noise. A node
whose palpation is not valid (after the follower's re-palpations) ends the
exploration: at the start this is "no cleft at the start", later "feature
lost" (the cleft's end, a corner whose two walls the palpation feels at once,
or a bend the predictor left).

Corrector (:func:`corrector_step`). ``g = P f`` (the sensed force on the
probe, projected into the plane), ``|g|`` is compared with ``eps_f`` by the
state machine; the step is ``L' g / |g|`` with ``L' = shrink L`` if the force
direction reversed since the previous corrector step (``g . g_prev < 0``),
else ``L' = L``; ``L`` starts at ``mu_c`` at every node. With ``shrink = 1``
this is exactly the paper's fixed-step corrector; the default ``shrink = 0.5``
halves the step at every overshoot (a bisection across the centre line), so
the corrector reaches ``|g| < eps_f`` in about ``log2(mu_c k_wall / eps_f)``
reversals instead of oscillating when ``mu_c > 2 eps_f / k_wall``. The state
machine also bounds the number of corrector steps (``max_corrector_steps``).
``eps_f`` must exceed every in-plane force that no corrector step can remove:
on a sloped surface the normal preload ``f_n`` puts about ``f_n * slope`` into a
fixed plane of motion (0.01-0.015 N on the kidney model at 1 mm depth), and a
smaller ``eps_f`` makes every corrector run to its bound, sliding the probe
along the cleft.

Cycling and its remedy (:class:`CleftMonitor`, :func:`monitor_node`). After
every new node ``i`` (the end of its corrector), ``progress = |x_i -
x_{i-N}|`` (N = ``window`` nodes, default 3) is compared with
``progress_fraction * N * mu_p`` (default 0.3): below it, the follower is
*cycling* (the corrector keeps returning the probe near where it was, Fig. 13,
x = 8-10 mm). Remedy (the paper's suggestion, on by default): the predictor
step is ``mu_p * m``; at every node found cycling the multiplier becomes
``m <- min(boost m, boost_max)`` (defaults 2 and 4), and after ``window``
consecutive nodes that are not cycling it relaxes, ``m <- max(1, m / boost)``
(the count restarts after every change), so a larger step breaks the
friction, stays large while the follower crosses a sticky stretch, and
returns to ``mu_p`` once it moves freely again. Fewer than N + 1 nodes: not
cycling. Progress along the path (the end condition ``travelled >=
distance``) sums each node-to-node displacement projected on the predictor
direction that led to it, so a corrector that pulls the probe back counts
negative and a cycling follower cannot reach its distance by going to and fro.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numba import njit

from .. import checks
from ..base import Block
from ..layout import Fields

__all__ = [
    "LeastConstraint", "ForceCorrector", "CleftMonitor", "TargetRamp",
    "sym_eig3", "least_constraint", "corrector_step", "monitor_node",
    "RECORD_FIELDS", "RECORD_SIZE",
]

_TINY = 1e-300


_PLANE_FIELDS = Fields("plane of motion", ("has_plane", 1), ("normal", 3))
_PLANE = _PLANE_FIELDS.size
_PL = _PLANE_FIELDS.at


def _plane_params(n: np.ndarray | None) -> np.ndarray:
    """``[has_plane, nx, ny, nz]``, the ``plane`` argument of :func:`least_constraint` and :func:`corrector_step`."""
    return _PLANE_FIELDS.pack(has_plane=0.0 if n is None else 1.0, normal=np.zeros(3) if n is None else n)


# ----------------------------------------------------------------------------
# kernels: symmetric 3x3 eigen-decomposition (cyclic Jacobi), flat row-major arrays


@njit(cache=True)
def sym_eig3(A, w, V, W):
    """Eigen-decomposition of the symmetric 3x3 ``A`` (flat, row-major, 9 values; only read).

    Writes the eigenvalues ascending into ``w`` (3) and the unit eigenvectors as
    the *columns* of ``V`` (flat row-major 3x3: ``V[3 i + j]`` is entry i of vector
    j); ``W`` (9) is scratch. Cyclic Jacobi rotations (Golub & Van Loan 8.5) until
    the off-diagonal mass is below ``1e-30`` of the Frobenius norm squared (at
    most 30 sweeps; 3x3 symmetric matrices need 4-6). ``A`` is symmetrized as
    ``(A + A^T) / 2``. Returns the number of sweeps.
    """
    for i in range(3):
        for j in range(3):
            W[3 * i + j] = 0.5 * (A[3 * i + j] + A[3 * j + i])
            V[3 * i + j] = 1.0 if i == j else 0.0
    sweeps = 0
    for sweep in range(30):
        off = W[1] * W[1] + W[2] * W[2] + W[5] * W[5]
        diag = W[0] * W[0] + W[4] * W[4] + W[8] * W[8]
        if off <= 1e-30 * (diag + 2.0 * off) or off < _TINY:
            break
        sweeps = sweep + 1
        for pair in range(3):
            if pair == 0:
                p, q = 0, 1
            elif pair == 1:
                p, q = 0, 2
            else:
                p, q = 1, 2
            apq = W[3 * p + q]
            if apq == 0.0:
                continue
            theta = (W[3 * q + q] - W[3 * p + p]) / (2.0 * apq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # columns: W J
                wkp = W[3 * k + p]
                wkq = W[3 * k + q]
                W[3 * k + p] = c * wkp - s * wkq
                W[3 * k + q] = s * wkp + c * wkq
            for k in range(3):  # rows: J^T (W J)
                wpk = W[3 * p + k]
                wqk = W[3 * q + k]
                W[3 * p + k] = c * wpk - s * wqk
                W[3 * q + k] = s * wpk + c * wqk
            W[3 * p + q] = 0.0
            W[3 * q + p] = 0.0
            for k in range(3):
                vkp = V[3 * k + p]
                vkq = V[3 * k + q]
                V[3 * k + p] = c * vkp - s * vkq
                V[3 * k + q] = s * vkp + c * vkq
    for i in range(3):
        w[i] = W[4 * i]
    # sort ascending (three elements: insertion sort of eigenpairs)
    for i in range(1, 3):
        j = i
        while j > 0 and w[j - 1] > w[j]:
            tmp = w[j - 1]
            w[j - 1] = w[j]
            w[j] = tmp
            for k in range(3):
                tmp = V[3 * k + j - 1]
                V[3 * k + j - 1] = V[3 * k + j]
                V[3 * k + j] = tmp
            j -= 1
    return sweeps


@njit(cache=True)
def least_constraint(K, plane, prev, direction, sv, S, W, V, w):
    """Direction of least constraint of the stiffness ``K`` (flat 3x3, N/m), with the sign rule.

    ``plane`` = ``[has_plane, nx, ny, nz]`` (unit n); ``prev`` (3) the previous
    direction. Writes ``direction`` (3, unit) and ``sv`` = ``(sigma_normal,
    sigma_wall, sigma_least)`` (N/m; see the module docstring); ``S``, ``W``, ``V``
    (9) and ``w`` (3) are scratch. Returns ``(anisotropy, wall_ratio)``
    (``sigma_least / sigma_wall``, ``sigma_wall / sigma_normal``; inf when a
    denominator is 0). Non-finite ``K``: direction 0, everything NaN.
    """
    finite = True
    for i in range(9):
        if not np.isfinite(K[i]):
            finite = False
    if not finite:
        for i in range(3):
            direction[i] = 0.0
            sv[i] = np.nan
        return np.nan, np.nan
    # S = K^T K
    trace = 0.0
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += K[3 * k + i] * K[3 * k + j]
            S[3 * i + j] = acc
        trace += S[4 * i]
    has_plane = plane[_PL.has_plane] > 0.5
    nx = plane[_PL.normal]
    ny = plane[_PL.normal + 1]
    nz = plane[_PL.normal + 2]
    if has_plane:
        # W = P S P + c n n^T, P = I - n n^T; use V as scratch for P
        V[0] = 1.0 - nx * nx
        V[1] = -nx * ny
        V[2] = -nx * nz
        V[3] = -ny * nx
        V[4] = 1.0 - ny * ny
        V[5] = -ny * nz
        V[6] = -nz * nx
        V[7] = -nz * ny
        V[8] = 1.0 - nz * nz
        for i in range(3):  # W = S P
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += S[3 * i + k] * V[3 * k + j]
                W[3 * i + j] = acc
        c = 1.0 + 2.0 * trace
        for i in range(3):  # S = P W + c n n^T
            ni = nx if i == 0 else (ny if i == 1 else nz)
            for j in range(3):
                nj = nx if j == 0 else (ny if j == 1 else nz)
                acc = 0.0
                for k in range(3):
                    acc += V[3 * i + k] * W[3 * k + j]
                S[3 * i + j] = acc + c * ni * nj
    sym_eig3(S, w, V, W)
    dx = V[0]
    dy = V[3]
    dz = V[6]
    if has_plane:
        dn = dx * nx + dy * ny + dz * nz
        dx -= dn * nx
        dy -= dn * ny
        dz -= dn * nz
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if norm > 0.0:
            dx /= norm
            dy /= norm
            dz /= norm
        # sigma_normal = |K n|
        kx = K[0] * nx + K[1] * ny + K[2] * nz
        ky = K[3] * nx + K[4] * ny + K[5] * nz
        kz = K[6] * nx + K[7] * ny + K[8] * nz
        sv[0] = math.sqrt(kx * kx + ky * ky + kz * kz)
    else:
        sv[0] = math.sqrt(w[2]) if w[2] > 0.0 else 0.0
    sv[1] = math.sqrt(w[1]) if w[1] > 0.0 else 0.0
    sv[2] = math.sqrt(w[0]) if w[0] > 0.0 else 0.0
    dot = dx * prev[0] + dy * prev[1] + dz * prev[2]
    if dot < 0.0 and abs(dot) >= 1e-12:
        dx = -dx
        dy = -dy
        dz = -dz
    direction[0] = dx
    direction[1] = dy
    direction[2] = dz
    anis = sv[2] / sv[1] if sv[1] > 0.0 else np.inf
    wall = sv[1] / sv[0] if sv[0] > 0.0 else np.inf
    return anis, wall


@njit(cache=True)
def corrector_step(f, plane, prev_dir, length, shrink, step, direction):
    """One corrector step along the in-plane force ``f`` (3, N, on the probe).

    Writes ``direction`` (unit ``P f``; 0 if ``P f = 0``) and ``step`` = ``L' direction``
    with ``L' = shrink * length`` if ``direction . prev_dir < 0`` (the force reversed)
    else ``length``. Returns ``(|P f|, L')``.
    """
    gx = f[0]
    gy = f[1]
    gz = f[2]
    if plane[_PL.has_plane] > 0.5:
        gn = gx * plane[_PL.normal] + gy * plane[_PL.normal + 1] + gz * plane[_PL.normal + 2]
        gx -= gn * plane[_PL.normal]
        gy -= gn * plane[_PL.normal + 1]
        gz -= gn * plane[_PL.normal + 2]
    mag = math.sqrt(gx * gx + gy * gy + gz * gz)
    if mag > 0.0 and np.isfinite(mag):
        gx /= mag
        gy /= mag
        gz /= mag
    else:
        gx = 0.0
        gy = 0.0
        gz = 0.0
    new_length = length
    if gx * prev_dir[0] + gy * prev_dir[1] + gz * prev_dir[2] < 0.0:
        new_length = shrink * length
    direction[0] = gx
    direction[1] = gy
    direction[2] = gz
    step[0] = new_length * gx
    step[1] = new_length * gy
    step[2] = new_length * gz
    return mag, new_length


# ----------------------------------------------------------------------------
# LeastConstraint: the predictor


_LC_PARAMS = Fields("LeastConstraint kernel parameters", ("plane", _PLANE), ("anisotropy_max", 1),
                    ("wall_ratio_min", 1))
_LC_INPUTS = Fields("LeastConstraint inputs", ("K", 9), ("previous", 3), ("length", 1))
_LC_OUTPUTS = Fields("LeastConstraint outputs", ("direction", 3), ("step", 3), ("singular_values", 3),
                     ("anisotropy", 1), ("wall_ratio", 1), ("valid", 1))
_LC_SCRATCH = Fields("LeastConstraint scratch", ("S", 9), ("W", 9), ("V", 9), ("w", 3))
_LC_STATE = Fields("LeastConstraint state", ("scratch", _LC_SCRATCH))
_LC_P = _LC_PARAMS.at
_LC_U = _LC_INPUTS.at
_LC_Y = _LC_OUTPUTS.at
_LC_X = _LC_STATE.at


@njit(cache=True)
def _least_constraint_output(k, x, u, p, y):
    anis, wall = least_constraint(u[_LC_U.K:_LC_U.K + 9], p[_LC_P.plane:_LC_P.plane + _PLANE],
                                  u[_LC_U.previous:_LC_U.previous + 3], y[_LC_Y.direction:_LC_Y.direction + 3], y[_LC_Y.singular_values:_LC_Y.singular_values + 3],
                                  x[_LC_X.scratch.S:_LC_X.scratch.S + 9], x[_LC_X.scratch.W:_LC_X.scratch.W + 9], x[_LC_X.scratch.V:_LC_X.scratch.V + 9], x[_LC_X.scratch.w:_LC_X.scratch.w + 3])
    length = u[_LC_U.length]
    for i in range(3):
        y[_LC_Y.step + i] = length * y[_LC_Y.direction + i]
    y[_LC_Y.anisotropy] = anis
    y[_LC_Y.wall_ratio] = wall
    ok = anis <= p[_LC_P.anisotropy_max] and wall >= p[_LC_P.wall_ratio_min]
    y[_LC_Y.valid] = 1.0 if ok else 0.0


class LeastConstraint(Block):
    """The predictor of Algorithm 2: the direction of least constraint of a stiffness estimate.

    Exactly :func:`least_constraint` and the cleft test of the module docstring.

    Inputs: ``K`` (9, N/m, row-major 3x3, e.g. ``ImpedanceEstimator.K``),
    ``previous`` (3, the previous predictor direction; any length), ``length``
    (1, m, the predictor step length). Outputs (direct feedthrough from every
    input): ``direction`` (3, unit), ``step`` (3, m, ``length * direction``),
    ``singular_values`` (3, N/m: sigma_normal, sigma_wall, sigma_least),
    ``anisotropy`` (1), ``wall_ratio`` (1), ``valid`` (1, 1.0 when the tensor
    looks like a cleft). State ``scratch`` (30, workspace of the eigen-solver).

    Args:
        plane_normal: normal of the plane of motion (3), or None for free 3-D motion.
        anisotropy_max: the cleft test's largest ``sigma_least / sigma_wall`` (in (0, 1]).
        wall_ratio_min: the cleft test's smallest ``sigma_wall / sigma_normal`` (>= 0).
    """

    output = staticmethod(_least_constraint_output)

    def __init__(self, plane_normal=(0.0, 0.0, 1.0), anisotropy_max=0.8, wall_ratio_min=0.3, **kw):
        super().__init__(**kw)
        self.plane_normal = None if plane_normal is None else checks.vector3(
            "LeastConstraint plane_normal", plane_normal, unit=True)
        self.declare_param("anisotropy_max", checks.in_range("LeastConstraint anisotropy_max", anisotropy_max, 0.0, 1.0,
                                                   lo_open=True))
        self.declare_param("wall_ratio_min", checks.in_range("LeastConstraint wall_ratio_min", wall_ratio_min, 0.0))
        _LC_INPUTS.declare_inputs(self)
        _LC_OUTPUTS.declare_outputs(self, nonfinite=("singular_values", "anisotropy", "wall_ratio"))
        _LC_STATE.declare_states(self, scratch=np.zeros(_LC_SCRATCH.size))

    def pack_params(self, values, dt):
        a = checks.in_range("LeastConstraint anisotropy_max", values["anisotropy_max"], 0.0, 1.0, lo_open=True)
        r = checks.in_range("LeastConstraint wall_ratio_min", values["wall_ratio_min"], 0.0)
        return _LC_PARAMS.pack(plane=_plane_params(self.plane_normal), anisotropy_max=a, wall_ratio_min=r)


# ----------------------------------------------------------------------------
# ForceCorrector


_FC_PARAMS = Fields("ForceCorrector kernel parameters", ("plane", _PLANE), ("shrink", 1))
_FC_INPUTS = Fields("ForceCorrector inputs", ("f", 3), ("previous", 3), ("length", 1))
_FC_OUTPUTS = Fields("ForceCorrector outputs", ("step", 3), ("direction", 3), ("magnitude", 1), ("length_next", 1))
_FC_P = _FC_PARAMS.at
_FC_U = _FC_INPUTS.at
_FC_Y = _FC_OUTPUTS.at


@njit(cache=True)
def _force_corrector_output(k, x, u, p, y):
    mag, new_length = corrector_step(u[_FC_U.f:_FC_U.f + 3], p[_FC_P.plane:_FC_P.plane + _PLANE],
                                     u[_FC_U.previous:_FC_U.previous + 3], u[_FC_U.length], p[_FC_P.shrink],
                                     y[_FC_Y.step:_FC_Y.step + 3], y[_FC_Y.direction:_FC_Y.direction + 3])
    y[_FC_Y.magnitude] = mag
    y[_FC_Y.length_next] = new_length


class ForceCorrector(Block):
    """The corrector step of Algorithm 2 along the sensed in-plane force (:func:`corrector_step`).

    Inputs: ``f`` (3, N, the filtered force on the probe), ``previous`` (3, the
    previous corrector direction, 0 at the first step of a node), ``length`` (1,
    m, the current corrector step length). Outputs (feedthrough): ``direction``
    (3), ``step`` (3, m), ``magnitude`` (1, N, ``|P f|``), ``length_next`` (1, m).

    Args:
        plane_normal: as for :class:`LeastConstraint`.
        shrink: step factor after a reversal of the force, in (0, 1]; 1 is the paper's fixed step.
    """

    output = staticmethod(_force_corrector_output)

    def __init__(self, plane_normal=(0.0, 0.0, 1.0), shrink=0.5, **kw):
        super().__init__(**kw)
        self.plane_normal = None if plane_normal is None else checks.vector3(
            "ForceCorrector plane_normal", plane_normal, unit=True)
        self.declare_param("shrink", checks.in_range("ForceCorrector shrink", shrink, 0.0, 1.0, lo_open=True))
        _FC_INPUTS.declare_inputs(self, units={"f": "N"})
        _FC_OUTPUTS.declare_outputs(self)

    def pack_params(self, values, dt):
        s = checks.in_range("ForceCorrector shrink", values["shrink"], 0.0, 1.0, lo_open=True)
        return _FC_PARAMS.pack(plane=_plane_params(self.plane_normal), shrink=s)


# ----------------------------------------------------------------------------
# CleftMonitor: progress, cycling and its remedy, end condition, per-node record

RECORD_FIELDS = (
    ("node", 3),              # node position (the corrector's end), m
    ("corrections", 1),       # corrector steps that led to this node
    ("force", 1),             # |P f| (N) when the node was accepted
    ("progress", 1),          # |x_i - x_{i-N}| (m), NaN with fewer than N + 1 nodes
    ("cycling", 1),           # 1.0 if cycling was detected at this node
    ("multiplier", 1),        # predictor step multiplier chosen at this node
    ("travelled", 1),         # progress along the path up to this node, m (monitor_node)
    ("K", 9),                 # stiffness estimate at the end of the palpation, N/m
    ("direction", 3),         # predictor direction from this node
    ("step", 3),              # predictor step from this node, m
    ("singular_values", 3),   # sigma_normal, sigma_wall, sigma_least, N/m
    ("valid", 1),             # cleft test of the palpation
    ("palpated", 1),          # 1.0 once the palpation at this node has run
)
RECORD = Fields("CleftMonitor node record", *RECORD_FIELDS)
RECORD_SIZE = RECORD.size
R = RECORD.at

MONITOR_PARAMS = Fields("CleftMonitor kernel parameters", ("mu_p", 1), ("distance", 1), ("window", 1),
                        ("progress_fraction", 1), ("boost", 1), ("boost_max", 1), ("remedy", 1), ("max_nodes", 1))
M = MONITOR_PARAMS.at
MONITOR_HEADER = Fields("CleftMonitor state header", ("seen", 1), ("multiplier", 1), ("travelled", 1),
                        ("cycling", 1), ("progress", 1), ("hold", 1), ("spare", 2))
MONITOR_STATE = Fields("CleftMonitor state", ("header", MONITOR_HEADER), ("ring", None), ("table", None))
X = MONITOR_STATE.at
_HEADER_INITIAL = MONITOR_HEADER.pack(seen=0.0, multiplier=1.0, travelled=0.0, cycling=0.0, progress=-1.0, hold=0.0,
                                      spare=(0.0, 0.0))


@njit(cache=True)
def monitor_node(ring, n_seen, window, node, direction, travelled, multiplier, hold, mu_p, fraction, boost,
                 boost_max, remedy):
    """Register node number ``n_seen`` (0-based) at ``node`` (3): progress, cycling test and remedy.

    ``direction`` (3) is the predictor direction that led from the previous node
    to this one. ``ring`` holds ``(window + 1) * 3`` values: the last ``window +
    1`` nodes (node j at slot ``j % (window + 1)``), updated in place; ``hold``
    counts the consecutive nodes without cycling since the multiplier last
    changed. Returns ``(travelled, progress, cycling, multiplier, hold)``: the
    progress along the path ``travelled + (x_i - x_{i-1}) . direction`` (m; a
    corrector that pulls the probe back counts negative, so cycling adds
    nothing), ``|x_i - x_{i-window}|`` (NaN when i < window), 1.0/0.0, the
    predictor multiplier and the new count (module docstring).
    """
    slots = window + 1
    if n_seen > 0:
        j = (n_seen - 1) % slots
        travelled += ((node[0] - ring[3 * j]) * direction[0] + (node[1] - ring[3 * j + 1]) * direction[1]
                      + (node[2] - ring[3 * j + 2]) * direction[2])
    progress = np.nan
    cycling = 0.0
    if n_seen >= window:
        j = (n_seen - window) % slots
        dx = node[0] - ring[3 * j]
        dy = node[1] - ring[3 * j + 1]
        dz = node[2] - ring[3 * j + 2]
        progress = math.sqrt(dx * dx + dy * dy + dz * dz)
        if progress < fraction * window * mu_p:
            cycling = 1.0
    if remedy > 0.5:
        if cycling > 0.5:
            multiplier = min(multiplier * boost, boost_max)
            hold = 0.0
        else:
            hold += 1.0
            if hold >= window and multiplier > 1.0:
                multiplier = max(1.0, multiplier / boost)
                hold = 0.0
    else:
        multiplier = 1.0
        hold = 0.0
    j = n_seen % slots
    ring[3 * j] = node[0]
    ring[3 * j + 1] = node[1]
    ring[3 * j + 2] = node[2]
    return travelled, progress, cycling, multiplier, hold


MONITOR_INPUTS = Fields("CleftMonitor inputs", ("n_nodes", 1), ("node", 3), ("corrections", 1), ("force", 1),
                        ("palpating", 1), ("K", 9), ("direction", 3), ("step", 3), ("singular_values", 3),
                        ("valid", 1))
_U = MONITOR_INPUTS.at
MONITOR_OUTPUTS = Fields("CleftMonitor outputs", ("step_length", 1), ("travelled", 1), ("done", 1), ("cycling", 1),
                         ("progress", 1), ("nodes", 1))
_Y = MONITOR_OUTPUTS.at


@njit(cache=True)
def _monitor_output(k, x, u, p, y):
    y[_Y.step_length] = p[M.mu_p] * x[X.header.multiplier]
    y[_Y.travelled] = x[X.header.travelled]
    max_nodes = int(p[M.max_nodes])
    y[_Y.done] = 1.0 if (x[X.header.travelled] >= p[M.distance] or x[X.header.seen] >= max_nodes) else 0.0
    y[_Y.cycling] = x[X.header.cycling]
    y[_Y.progress] = x[X.header.progress]
    y[_Y.nodes] = x[X.header.seen]


@njit(cache=True)
def _monitor_update(k, x, u, p):
    window = int(p[M.window])
    max_nodes = int(p[M.max_nodes])
    ring_size = 3 * (window + 1)
    table = X.ring + ring_size
    n_nodes = int(u[_U.n_nodes] + 0.5)
    seen = int(x[X.header.seen])
    if n_nodes > seen and seen < max_nodes:
        # a new node (the state machine counts them; one per tick at most)
        # the direction that led here: the one recorded while palpating the previous node
        prev = table + (seen - 1) * RECORD_SIZE + R.direction if seen > 0 else table + R.direction
        trav, prog, cyc, mult, hold = monitor_node(x[X.ring:X.ring + ring_size], seen, window,
                                                   u[_U.node:_U.node + 3], x[prev:prev + 3], x[X.header.travelled],
                                                   x[X.header.multiplier], x[X.header.hold], p[M.mu_p], p[M.progress_fraction], p[M.boost],
                                                   p[M.boost_max], p[M.remedy])
        x[X.header.hold] = hold
        row = table + seen * RECORD_SIZE
        for i in range(3):
            x[row + R.node + i] = u[_U.node + i]
        x[row + R.corrections] = u[_U.corrections]
        x[row + R.force] = u[_U.force]
        x[row + R.progress] = prog
        x[row + R.cycling] = cyc
        x[row + R.multiplier] = mult
        x[row + R.travelled] = trav
        x[X.header.travelled] = trav
        x[X.header.progress] = prog
        x[X.header.cycling] = cyc
        x[X.header.multiplier] = mult
        x[X.header.seen] = seen + 1
    seen = int(x[X.header.seen])
    if u[_U.palpating] > 0.5 and seen > 0:
        # while palpating node seen - 1, keep its latest estimate (the last write is what the machine used)
        row = table + (seen - 1) * RECORD_SIZE
        for i in range(9):
            x[row + R.K + i] = u[_U.K + i]
        for i in range(3):
            x[row + R.direction + i] = u[_U.direction + i]
            x[row + R.step + i] = u[_U.step + i]
            x[row + R.singular_values + i] = u[_U.singular_values + i]
        x[row + R.valid] = u[_U.valid]
        x[row + R.palpated] = 1.0


class CleftMonitor(Block):
    """Progress of a cleft follower: path length, cycling and its remedy, end condition, node records.

    Event-driven by its inputs, at its own rate (run it at the state machine's):
    when ``n_nodes`` (a count kept by the state machine) exceeds the nodes seen,
    node number ``seen`` is registered at ``node`` (:func:`monitor_node`: path
    length, progress over the last ``window`` nodes, cycling, predictor
    multiplier); while ``palpating > 0.5`` the latest estimate (``K``,
    ``direction``, ``step``, ``singular_values``, ``valid``) is written into the
    current node's record, so the record holds exactly what the state machine
    saw at the end of the palpation.

    Outputs (from the state, no feedthrough): ``step_length`` (1, m, ``mu_p *
    multiplier``), ``travelled`` (1, m, progress along the predictor directions),
    ``done`` (1: travelled >= distance or
    ``max_nodes`` nodes), ``cycling`` (1), ``progress`` (1, m; -1 before the first
    window, NaN in the records), ``nodes`` (1).
    The node table is the state ``table`` (``max_nodes`` x :data:`RECORD_SIZE`,
    fields :data:`RECORD_FIELDS`), read with :meth:`records`.

    Args:
        mu_p: predictor step, m (> 0). distance: path length to explore, m (> 0).
        max_nodes: size of the table (structural). window: N, nodes (>= 1).
        progress_fraction: cycling when progress < fraction * N * mu_p (> 0).
        boost, boost_max: remedy multiplier factor (> 1) and cap (>= 1).
        remedy: apply the remedy (True) or only detect cycling (False).
    """

    output = staticmethod(_monitor_output)
    update = staticmethod(_monitor_update)

    def __init__(self, mu_p, distance, max_nodes=200, window=3, progress_fraction=0.3, boost=2.0, boost_max=4.0,
                 remedy=True, **kw):
        super().__init__(**kw)
        self.max_nodes = checks.count("CleftMonitor max_nodes", max_nodes)
        self.window = checks.count("CleftMonitor window", window)
        values = dict(mu_p=mu_p, distance=distance, progress_fraction=progress_fraction, boost=boost,
                      boost_max=boost_max, remedy=1.0 if remedy else 0.0)
        self._check(values)
        for name, v in values.items():
            self.declare_param(name, v)
        MONITOR_INPUTS.declare_inputs(self)
        MONITOR_OUTPUTS.declare_outputs(self, nonfinite=("progress",))  # progress: NaN until a window of nodes
        self.declare_no_feedthrough()
        MONITOR_STATE.declare_states(self, header=_HEADER_INITIAL, ring=np.zeros(3 * (self.window + 1)),
                                     table=np.zeros((self.max_nodes, RECORD_SIZE)), nonfinite=("header", "table"))

    @staticmethod
    def _check(values):
        out = {
            "mu_p": checks.in_range("CleftMonitor mu_p (m)", values["mu_p"], 0.0, lo_open=True),
            "distance": checks.in_range("CleftMonitor distance (m)", values["distance"], 0.0, lo_open=True),
            "progress_fraction": checks.in_range("CleftMonitor progress_fraction", values["progress_fraction"], 0.0,
                                       lo_open=True),
            "boost": checks.in_range("CleftMonitor boost", values["boost"], 1.0, lo_open=True),
            "boost_max": checks.in_range("CleftMonitor boost_max", values["boost_max"], 1.0),
            "remedy": checks.in_range("CleftMonitor remedy", values["remedy"], 0.0, 1.0),
        }
        return out

    def pack_params(self, values, dt):
        v = self._check(values)
        return MONITOR_PARAMS.pack(mu_p=v["mu_p"], distance=v["distance"], window=float(self.window),
                                   progress_fraction=v["progress_fraction"], boost=v["boost"],
                                   boost_max=v["boost_max"], remedy=v["remedy"], max_nodes=float(self.max_nodes))

    def records(self, state: dict) -> dict[str, np.ndarray]:
        """``{field: (n, width) array}`` of the registered nodes from ``sim.get_state(<monitor>)``."""
        n = int(np.asarray(state["header"]).ravel()[MONITOR_HEADER.offset("seen")])
        table = np.asarray(state["table"]).reshape(self.max_nodes, RECORD_SIZE)[:n]
        return {name: table[:, RECORD.offset(name):RECORD.end(name)].copy() for name in RECORD.names}


# ----------------------------------------------------------------------------
# TargetRamp: a rate-limited reference


_RAMP_MOTION = Fields("TargetRamp motion", ("p", 3), ("v", 3), ("arrived", 1))
_RAMP_STATE = Fields("TargetRamp state", ("motion", _RAMP_MOTION))
_RAMP_INPUTS = Fields("TargetRamp inputs", ("target", 3), ("speed", 1))
_RAMP_OUTPUTS = Fields("TargetRamp outputs", ("p", 3), ("v", 3), ("arrived", 1))
_RAMP_PARAMS = Fields("TargetRamp kernel parameters", ("T", 1))
_RAMP_X = _RAMP_STATE.at
_RAMP_U = _RAMP_INPUTS.at
_RAMP_Y = _RAMP_OUTPUTS.at
_RAMP_P = _RAMP_PARAMS.at


@njit(cache=True)
def _ramp_output(k, x, u, p, y):
    for i in range(3):
        y[_RAMP_Y.p + i] = x[_RAMP_X.motion.p + i]
        y[_RAMP_Y.v + i] = x[_RAMP_X.motion.v + i]
    y[_RAMP_Y.arrived] = x[_RAMP_X.motion.arrived]


@njit(cache=True)
def _ramp_update(k, x, u, p):
    T = p[_RAMP_P.T]
    dx = u[_RAMP_U.target] - x[_RAMP_X.motion.p]
    dy = u[_RAMP_U.target + 1] - x[_RAMP_X.motion.p + 1]
    dz = u[_RAMP_U.target + 2] - x[_RAMP_X.motion.p + 2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    reach = u[_RAMP_U.speed] * T
    if dist <= reach * (1.0 + 1e-9) or dist == 0.0:
        for i in range(3):
            x[_RAMP_X.motion.v + i] = (u[_RAMP_U.target + i] - x[_RAMP_X.motion.p + i]) / T
            x[_RAMP_X.motion.p + i] = u[_RAMP_U.target + i]
        x[_RAMP_X.motion.arrived] = 1.0
    else:
        scale = reach / dist
        x[_RAMP_X.motion.p] += scale * dx
        x[_RAMP_X.motion.p + 1] += scale * dy
        x[_RAMP_X.motion.p + 2] += scale * dz
        x[_RAMP_X.motion.v] = scale * dx / T
        x[_RAMP_X.motion.v + 1] = scale * dy / T
        x[_RAMP_X.motion.v + 2] = scale * dz / T
        x[_RAMP_X.motion.arrived] = 0.0


class TargetRamp(Block):
    """A reference that moves in a straight line towards its ``target`` at ``speed``.

    At each tick (period T) the position moves ``min(speed T, distance)`` towards
    the target. Inputs: ``target`` (3, m), ``speed`` (1, m/s, >= 0). Outputs (from
    the state, no feedthrough): ``p`` (3, m), ``v`` (3, m/s, the velocity of the
    last move), ``arrived`` (1, 1.0 once the position equals the target).
    Args: ``x0`` (3, m), the initial position.
    """

    output = staticmethod(_ramp_output)
    update = staticmethod(_ramp_update)

    def __init__(self, x0, **kw):
        super().__init__(**kw)
        x0 = checks.vector3("TargetRamp x0 (m)", x0)
        _RAMP_INPUTS.declare_inputs(self, units={"target": "m", "speed": "m/s"})
        _RAMP_OUTPUTS.declare_outputs(self, units={"p": "m", "v": "m/s"})
        self.declare_no_feedthrough()
        _RAMP_STATE.declare_states(self, motion=_RAMP_MOTION.pack(p=x0, v=np.zeros(3), arrived=1.0))

    def pack_params(self, values, dt):
        return _RAMP_PARAMS.pack(T=self.period(dt))
