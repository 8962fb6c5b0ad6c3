"""Active palpation: a Gaussian-process level-set search for the boundary between two materials.

:func:`active_search` is a planner beside :func:`~palpate.diagrams.exploration.kernel.kernel_search`
(the same kinds of field, the same node evaluation, the same result type). After a
coarse design it palpates, one node at a time, the candidate whose material is most in
doubt, discounted by the robot's travel to it, until the expected number of grid nodes
it gets wrong falls to a stated fraction of the grid (or every candidate's material is
known with a stated confidence).

The exact rules implemented
---------------------------
Candidates. ``area = (x_min, x_max, y_min, y_max)`` in m, both extents integer
multiples of ``step_min``; the candidates are the nodes ``(x_min + i step_min, y_min + j
step_min)``, 0 <= i <= n_x = W / step_min, 0 <= j <= n_y = H / step_min, of that full
grid. A node is palpated at most once.

Design (``levels`` 0). ``design_step = step_min 2^k``, ``k = max(0, floor(log2(min(n_x,
n_y) / 4)))``: the largest power-of-two multiple of step_min with at least 4 intervals
along the shorter side (16 mm at 1 mm: 4 mm, a 5 x 5 design). The design nodes are the
grid nodes whose indices i and j are both multiples of 2^k (plus the last index of an
axis that is not one), palpated in the kernel search's serpentine raster (rows of
increasing y, alternating +x and -x). Any disc of radius above ``design_step /
sqrt(2)`` inside the area holds a design node, so an inclusion that size is always seen.

Evaluation. Each node is evaluated by the kernel search's own evaluator
(``kernel._Evaluator``): the same placement (``surface=``), palpation, criterion
(``"V"``, ``"K_nn"`` or a callable of K) and failure rules. Modelled value ``g = log c``
of the criterion c (``log_criterion=True``, the default: V is a product of three
stiffnesses, so the two materials differ by a ratio -- about 7 on the Fig. 11 phantom --
and a relative estimation error has one size on both sides), or ``g = c``. A node whose c
is NaN (failed) or, on the log scale, not positive is palpated but not modelled.

Level and materials (after every palpation). ``h`` = the two-means split
(:func:`~palpate.diagrams.exploration.criteria.two_means_threshold`) of the
modelled g; the *stiff* group is g > h. ``D`` = mean g of the stiff group minus that of
the other; ``s_w`` = 1.4826 x the median over the modelled nodes of |g - median of its
group|; ``G`` = the gap between the groups (lowest stiff g minus highest other g).
Two materials are present when both groups are non-empty and ``D > separation s_w``
(default 6: each group's mean more than 3 robust spreads from the split, the rule of
the stiffness feature of :func:`~palpate.diagrams.exploration.pipeline.explore`) or ``G >
separation s_w / 2`` (a clean gap; it keeps a small inclusion, whose few nodes barely
move D, from being taken for noise). On
Gaussian noise alone (one material, 25 nodes) the first fires for about 1 % of designs,
the second for about 0.3 %. Otherwise the search stops (``"one_material"``) and
``is_stiff`` is False everywhere.

What the Gaussian process models, and why not the criterion. Issue 16 asks for a
Gaussian process over the criterion (V or K_nn). The default (``model="boundary"``)
departs from that: its GP regresses a signed distance built from the criterion's
classification, not log V itself. The criterion still decides everything material:
the level is estimated from the criterion data (the two-means split h of log V, below),
and each node's side of the boundary is its criterion's side of h. The GP over log V
itself is kept (``model="criterion"``) but measured much worse: on the 1 mm grid of the
three 16 x 16 mm phantoms, palpated physically, it palpates 46.4, 45.0 and 49.8 % of
the grid (the last at the cap), the boundary model 13.8, 15.2 and 23.2 % (numbers below), because a stationary GP fits a two-valued jump
poorly and its posterior stays unsure between samples.

The Gaussian process. ``sklearn.gaussian_process.GaussianProcessRegressor`` with the
kernel ``C Matern(l, nu) + W``, inputs the lattice indices (units of step_min), ``nu``
1.5 by default; C and l (and W where said) are fitted by maximum marginal likelihood
after every palpation: L-BFGS-B from the previous fit plus one restart from a
log-uniform random point (the first fit from C = 1, l = design_step, with two
restarts; restarts seeded by ``seed``); l in [0.5, the area's diagonal]. What it models
(``model``):

* ``"boundary"`` (default): an implicit function of the boundary, the GP-implicit-surface
  construction (Williams and Fitzgibbon 2007) on the criterion's classification. Node i
  gets ``y_i = s_i d_i / 2``: ``s_i = +1`` in the stiff group, -1 otherwise, ``d_i`` its
  distance (step_min) to the nearest modelled node of the other group -- the boundary
  lies between them, so ``|y|`` estimates the distance to it. A signed distance is
  smooth where the criterion jumps, so a stationary kernel fits it. Prior mean 0 (an
  unexplored point is on the boundary), C in [1e-2, 1e4] step_min^2, W fitted in
  [1e-4, 1e2] step_min^2 (the misfit of the distance estimate). Level 0.
* ``"criterion"``: the modelled g itself, standardised (sample mean 0, std 1), prior mean
  0, C in [1e-2, 1e2]; W is fixed to the measurement noise ``max(s_w, D / 100)^2``
  (standardised), not fitted (the likelihood explains a two-valued field as noise and
  then never becomes confident). Level ``h`` standardised. Kept for comparison: a
  stationary GP fits a jump poorly, so its posterior stays unsure in every region
  between samples (46.4, 45.0, 49.8 % of the grid palpated on the three phantoms).

The posterior is the latent function's: mean mu(x), std sigma(x) (W left out). The
misclassification probability of a node is ``p(x) = Phi(-|mu(x) - level| / sigma(x))``.

Acquisition (``acquisition``). ``"U"`` (default; Echard et al. 2011's learning function,
the level-set form of uncertainty sampling): ``a(x) = -|mu(x) - level| / sigma(x)``,
dimensionless, largest where p is. ``"straddle"`` (Bryan et al. 2005): ``a(x) = (beta
sigma(x) - |mu(x) - level|) / sqrt(C)``, beta = 1.96, in units of the fitted prior
standard deviation. Eligible: the unpalpated candidates with ``p(x) > tolerance``.

Expected misclassification (after every fit). ``E = (sum over unobserved grid nodes of
p(x) + the observed nodes where mu > level disagrees with their own material) / N``,
N the grid's node count, a fraction of the grid: the posterior expectation of the
fraction of grid nodes ``is_stiff`` gets wrong. A node is *observed* when it is
palpated and modelled; its material is then its criterion's side of h (with materials
about 7 times apart, measurement noise does not flip it), so it adds 0 or 1, not its p.
Counting p at observed nodes instead would add about 1 % of the grid (the nodes beside
the boundary keep p near 0.05 through the fitted white noise) that the data already
settle.

Travel cost. The next node is the eligible candidate that maximises ``a(x) -
travel_cost |x - x_last| / step_min``, x_last the node palpated last: ``travel_cost``
(default 0.05, dimensionless) is the acquisition one step_min of travel costs (with
``"U"``: 0.05 posterior standard deviations of margin per step_min; crossing a 16 mm area
at 1 mm costs 0.8). Ties go to the lowest flat index ``j (n_x + 1) + i``.

Stop (``extras["stop_reason"]``), checked in this order after every fit.
``"exhausted"`` when every candidate is palpated; ``"confident"``: no unpalpated
candidate has ``p(x) > tolerance`` (default ``Phi(-beta)`` = 0.025: every node's material
known at 97.5 %; with ``"U"`` this is Echard's ``min U >= 1.96``); ``"expected_error"``:
``E <= expected_error`` (default ``DEFAULT_EXPECTED_ERROR`` = 0.01: the planner stops when
it expects to get at most 1 % of the grid wrong, the error the issue allows;
``expected_error=None`` leaves only the per-node rule); ``"max_palpations"`` at ``max_palpations``
nodes (default half the grid, at least the design: past that a raster costs at most
twice as much); ``"one_material"`` (above); ``"no_model"`` when fewer than 3 nodes can be
modelled.

Measured (``active_study``: the 16 x 16 mm phantoms on the 1 mm grid, 289 nodes; function
fields at relative noise 0.05 and 0.1, seeds 0-4, 10 runs; physical: each node palpated by
the compiled Palpator; misclassified % of the grid / palpated % of the grid / simulated s
with moves at 5 mm/s). Fig. 11: active 0.69 / 13.8 / 176 physical (function 0.69 / 13.8
/ 178, every run), kernel search 0.35 / 36.3 / 434, raster 0 / 100 / 1120. Round
inclusion: active 0.35 / 15.2 / 191 (function 0.35 / 15.2 / 192, every run), kernel 0 / 40.1 / 474. Two
inclusions: active 0.35 / 23.2 / 287 (function 0.35 / 21.1-24.2 / 266-306), kernel 0 /
58.1 / 688. The per-node rule alone (``expected_error=None``) stops later with nothing
misclassified: 19.0 / 20.8 / 27.0 % palpated. With ``expected_error=0.005`` the Fig. 11
search stops at 45 nodes (15.6 %, 0.69 % wrong), the round inclusion at 17.6 %, two
inclusions at 24.6 %. E is the model's own estimate, not a guarantee: at the stop the
realised error was below it on these phantoms, but on a 12 mm disc (169 nodes, test
field) the 1 % rule stopped with 3 nodes wrong (1.8 %) at E = 0.9 %; the per-node rule is
the stricter one. Tried and not kept: travel_cost 0, 0.02, 0.1, straddle, nu 0.5 or 2.5
(Fig. 11 at 0.005: 14.5-19.4 % palpated, none both within 15 % and 1 %), and a one-step
look-ahead acquisition minimising the expected E after the next palpation (Fig. 11 stops
at 14.5 % with 1.4 % wrong: its posterior grows confident while one node stays wrong).

Classifier. ``result.is_stiff(x, y)``: ``mu(x, y) > level`` of the final Gaussian process
(fitted on every palpated node), defined anywhere; all False for ``"one_material"`` and
``"no_model"``. ``result.one_material`` is True for ``"one_material"``, and then
``result.threshold`` is NaN; otherwise the threshold is the criterion value at h.

Criterion values and the area: as for the kernel search (its module docstring): a value that is
not finite, or a V or K_nn that is not positive, raises a ValueError naming the node, and an
area outside a Tissue's maps (``Tissue.bounds``) is refused before the first palpation.

Result. A :class:`~palpate.diagrams.exploration.kernel.KernelSearchResult`:
``levels`` 0 for the design and 1 for the active picks, ``levels_total = 1``,
``step_max = design_step``, ``eps`` NaN and ``pairs`` empty (nothing is compared pairwise;
``steps`` does not apply). ``extras``: ``"planner"`` ("active"), ``"model"``,
``"acquisition"``, ``"stop_reason"``, ``"threshold"`` (h on the g scale),
``"threshold_criterion"`` (the criterion value at h), ``"level"`` (the GP's level),
``"contrast"`` (D), ``"spread"`` (s_w), ``"gp"`` (the final GaussianProcessRegressor; inputs
are ``(x - x_min, y - y_min) / step_min``), ``"kernel"`` (its fitted kernel, text),
``"y_mean"``, ``"y_std"`` (the criterion model's standardisation), ``"max_p"`` (the largest p
over unpalpated candidates before every pick and at the end), ``"expected_misclassified"``
(E, a fraction of the grid, at the same times), ``"expected_error"``, ``"design_step"``,
``"tolerance"``, ``"travel_cost"``, ``"beta"``, ``"log_criterion"``, ``"separation"``, and
``"grid_history"``: a list of ``(n_palpated, stiff)``, the classifier's verdict ``mu > level``
on every grid node (bool, shape ``grid_shape``) each time the model was fitted (the last
is the final classifier's).

The GP's linear algebra runs on one BLAS thread (``threadpoolctl``): its matrices are
small, and threads only contend on a shared machine.
"""

from __future__ import annotations

import math
import numbers
import time
import warnings
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

from palpate.blocks.checks import in_range, non_negative, positive
from palpate.plants.tissue import Tissue

from .areas import area_within
from .kernel import KernelSearchResult, _Evaluator, grid_counts, result_from_rows
from .criteria import SEPARATION, material_groups, two_means_threshold

__all__ = [
    "active_search", "design_nodes", "straddle", "u_function", "misclassification_probability",
    "material_groups", "implicit_targets", "BETA", "DEFAULT_TRAVEL_COST", "DEFAULT_TOLERANCE",
    "MODELS", "ACQUISITIONS",
]

BETA = 1.96
"""Straddle width, posterior standard deviations."""
DEFAULT_TRAVEL_COST = 0.05
"""Acquisition lost per step_min travelled (dimensionless)."""
DEFAULT_TOLERANCE = 0.5 * math.erfc(BETA / math.sqrt(2.0))
"""Phi(-BETA) = 0.025: the largest misclassification probability a candidate may keep."""
DEFAULT_EXPECTED_ERROR = 0.01
"""Stop when the grid's expected misclassified fraction falls to this (the 1 % the search may get wrong)."""
MODELS = ("boundary", "criterion")
ACQUISITIONS = ("U", "straddle")


def straddle(mu, sigma, level: float, beta: float = BETA) -> np.ndarray:
    """The straddle acquisition ``beta sigma - |mu - level|`` (units of mu), elementwise."""
    return beta * np.asarray(sigma, dtype=np.float64) - np.abs(np.asarray(mu, dtype=np.float64) - level)


def u_function(mu, sigma, level: float) -> np.ndarray:
    """Echard's U: ``|mu - level| / sigma``, dimensionless (inf where sigma = 0 < |mu - level|, 0 where both are 0)."""
    mu = np.asarray(mu, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    gap = np.abs(mu - level)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(sigma > 0, gap / np.where(sigma > 0, sigma, 1.0), np.where(gap > 0, np.inf, 0.0))


def misclassification_probability(mu, sigma, level: float) -> np.ndarray:
    """``Phi(-|mu - level| / sigma)``: the posterior probability that the side of ``level`` is wrong."""
    from scipy.special import ndtr

    return ndtr(-u_function(mu, sigma, level))



def implicit_targets(positions, stiff) -> np.ndarray:
    """``s d / 2`` per node: +1/-1 for stiff/soft times half the distance to the nearest node of the other group.

    ``positions`` (n, 2) in any length unit (the result is in it); ``stiff`` (n,) bool with
    both groups non-empty.
    """
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    stiff = np.asarray(stiff, dtype=bool).reshape(-1)
    if stiff.all() or not stiff.any():
        raise ValueError("stiff: both groups must be non-empty to place a boundary between them")
    d = np.empty(pos.shape[0])
    for side in (True, False):
        own = stiff == side
        d[own] = cKDTree(pos[~own]).query(pos[own])[0]
    return np.where(stiff, 0.5, -0.5) * d


def design_nodes(nx: int, ny: int, step_min: float, design_step: float | None = None):
    """``(nodes, design_step)``: the design's lattice indices (i, j) in serpentine order and its spacing (m).

    ``nx``, ``ny``: intervals of the full grid along x and y; the rule is the module docstring's.
    """
    if design_step is None:
        m = 2 ** max(0, math.floor(math.log2(min(nx, ny) / 4.0))) if min(nx, ny) >= 4 else 1
    else:
        ratio = design_step / step_min
        m = int(round(ratio))
        if m < 1 or abs(ratio - m) > 1e-9 * ratio:
            raise ValueError(f"design_step must be a positive integer multiple of step_min = {step_min:g} m, "
                             f"got {design_step!r}")

    def axis(n):
        idx = list(range(0, n + 1, m))
        return idx if idx[-1] == n else idx + [n]

    cols, nodes = axis(nx), []
    for r, j in enumerate(axis(ny)):
        nodes += [(i, j) for i in (cols if r % 2 == 0 else cols[::-1])]
    return nodes, m * step_min


def _choice(field: str, value, options) -> str:
    if value not in options:
        raise ValueError(f"{field} must be one of {', '.join(repr(o) for o in options)}, got {value!r}")
    return value


class _Model:
    """The Gaussian process of ``model``, refitted after every palpation (module docstring)."""

    def __init__(self, model: str, design_length: float, diagonal: float, nu: float, seed: int):
        self.model = model
        self.design_length = design_length
        self.diagonal = max(diagonal, 1.0)
        self.nu = nu
        self.rng = np.random.default_rng(seed)
        self.gp = None
        self.level = 0.0
        self.y_mean, self.y_std = 0.0, 1.0

    def _kernel(self, noise: float | None):
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        c_bounds = (1e-2, 1e4) if self.model == "boundary" else (1e-2, 1e2)
        if self.gp is None:
            c0, l0 = 1.0, self.design_length
        else:
            c0 = float(np.clip(self.gp.kernel_.k1.k1.constant_value, *c_bounds))
            l0 = float(self.gp.kernel_.k1.k2.length_scale)
        white = WhiteKernel(1e-2, (1e-4, 1e2)) if noise is None else WhiteKernel(noise, "fixed")
        if noise is None and self.gp is not None:
            white = WhiteKernel(float(self.gp.kernel_.k2.noise_level), (1e-4, 1e2))
        return (ConstantKernel(c0, c_bounds) * Matern(l0, (0.5, self.diagonal), nu=self.nu) + white)

    def fit(self, lattice: np.ndarray, g: np.ndarray, groups: dict) -> None:
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor

        if self.model == "boundary":
            y = implicit_targets(lattice, groups["stiff"])
            self.level, noise = 0.0, None
        else:
            self.y_mean = float(g.mean())
            self.y_std = float(g.std()) or 1.0
            y = (g - self.y_mean) / self.y_std
            self.level = (groups["threshold"] - self.y_mean) / self.y_std
            noise = max(groups["spread"], 0.01 * groups["contrast"]) ** 2 / self.y_std ** 2
        gp = GaussianProcessRegressor(kernel=self._kernel(noise), normalize_y=False,
                                      n_restarts_optimizer=2 if self.gp is None else 1,
                                      random_state=int(self.rng.integers(2**31 - 1)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gp.fit(lattice, y)
        self.gp = gp

    @property
    def prior_std(self) -> float:
        return math.sqrt(float(self.gp.kernel_.k1.k1.constant_value))

    def latent(self, X: np.ndarray):
        """Posterior mean and latent std (white noise left out) at X (step_min units)."""
        mu, sd = self.gp.predict(X, return_std=True)
        noise = float(self.gp.kernel_.k2.noise_level)
        return mu, np.sqrt(np.maximum(sd * sd - noise, 0.0))


def active_search(field, area, step_min: float, palpate=None, *, criterion="V", surface=None,
                  model: str = "boundary", acquisition: str = "U", design_step: float | None = None,
                  log_criterion: bool = True, travel_cost: float = DEFAULT_TRAVEL_COST,
                  tolerance: float = DEFAULT_TOLERANCE, beta: float = BETA, max_palpations: int | None = None,
                  nu: float = 1.5, separation: float = SEPARATION, accept_unconverged: bool = True,
                  progress: Callable | None = None, seed: int = 0,
                  expected_error: float | None = DEFAULT_EXPECTED_ERROR) -> KernelSearchResult:
    """Locate the boundary between two materials with a Gaussian-process level-set search.

    Args:
        field: a ``palpate.plants.Tissue`` (each node palpated physically) or a function
            ``f(x, y)`` (m) returning V ((N/m)^3) or K (3x3, N/m), as for ``kernel_search``.
        area: ``(x_min, x_max, y_min, y_max)`` in m, extents integer multiples of step_min.
        step_min: spacing of the candidate grid, m.
        palpate: for a Tissue, ``palpate(point (3,), normal (3,))`` (default: a
            :class:`~palpate.diagrams.exploration.palpation.Palpator` of the tissue).
        criterion: ``"V"`` (Eq. 18, default), ``"K_nn"`` (N/m) or a callable of K.
        surface: for a Tissue, where the nodes are placed (``height(x, y)`` m,
            ``normal(x, y)``); default the tissue's own HeightMap.
        model: ``"boundary"`` (default) or ``"criterion"``: what the GP models (module docstring).
        acquisition: ``"U"`` (default) or ``"straddle"``.
        design_step: spacing of the initial design, m, a multiple of step_min (default:
            the module docstring's rule, from area and step_min only).
        log_criterion: model log(criterion) (default True) or the criterion itself.
        travel_cost: >= 0, dimensionless: acquisition lost per step_min of travel from
            the node palpated last.
        tolerance: in (0, 1): the per-node rule: only candidates whose misclassification
            probability exceeds it are eligible, and the search stops when none is
            (default Phi(-beta) = 0.025).
        expected_error: in (0, 1) or None: stop when the expected misclassified fraction
            of the grid (module docstring) is at most this (default 0.01); None: no such stop.
        beta: straddle width, posterior standard deviations (> 0).
        max_palpations: cap on the nodes palpated (default half the grid's nodes, at
            least the design's).
        nu: Matern smoothness, one of 0.5, 1.5, 2.5, inf.
        separation: two materials when their contrast exceeds this many robust
            within-group spreads (> 0; module docstring).
        accept_unconverged: as for ``kernel_search``.
        progress: optional callback ``progress(n_done, node_xy)`` after each node.
        seed: seed of the hyperparameter fit's random restarts.

    Returns: a :class:`~palpate.diagrams.exploration.kernel.KernelSearchResult`
    (module docstring: levels, extras, classifier). Raises ValueError naming the bad argument.
    """
    step_min = positive("step_min (m)", step_min)
    area, nx, ny = grid_counts(area, step_min, step_min)
    if isinstance(field, Tissue):
        area_within(area, field.bounds, "the tissue's maps (Tissue.bounds)")
    if design_step is not None:
        design_step = positive("design_step (m)", design_step)
    model = _choice("model", model, MODELS)
    acquisition = _choice("acquisition", acquisition, ACQUISITIONS)
    travel_cost = non_negative("travel_cost (a dimensionless cost per step_min of travel)", travel_cost)
    tolerance = in_range("tolerance (a misclassification probability)", tolerance, 0.0, 1.0, lo_open=True, hi_open=True)
    if expected_error is not None:
        expected_error = in_range("expected_error (a fraction of the grid)", expected_error, 0.0, 1.0, lo_open=True,
                                  hi_open=True)
    if isinstance(beta, bool) or not isinstance(beta, numbers.Real) or not (math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be a positive finite number of standard deviations, got {beta!r}")
    beta = float(beta)
    if isinstance(nu, bool) or nu not in (0.5, 1.5, 2.5, math.inf):
        raise ValueError(f"nu must be one of 0.5, 1.5, 2.5, inf (the Matern smoothness), got {nu!r}")
    if isinstance(separation, bool) or not isinstance(separation, numbers.Real) or not (
            math.isfinite(separation) and separation > 0):
        raise ValueError(f"separation must be a positive finite number of within-group spreads, got {separation!r}")
    separation = float(separation)
    if not isinstance(log_criterion, bool):
        raise ValueError(f"log_criterion must be True or False, got {log_criterion!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    design, design_step = design_nodes(nx, ny, step_min, design_step)
    n_full = (nx + 1) * (ny + 1)
    if max_palpations is None:
        max_palpations = max(len(design), n_full // 2)
    elif (isinstance(max_palpations, bool) or not isinstance(max_palpations, numbers.Integral)
          or not len(design) <= max_palpations <= n_full):
        raise ValueError(f"max_palpations must be an integer from the design's {len(design)} nodes to the "
                         f"grid's {n_full}, got {max_palpations!r}")
    max_palpations = int(max_palpations)
    evaluate = _Evaluator(field, palpate, criterion, accept_unconverged, surface)
    x0, _, y0, _ = area
    started = time.perf_counter()

    gi, gj = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1))
    grid = np.column_stack([gi.ravel(), gj.ravel()]).astype(np.float64)
    palpated = np.zeros(grid.shape[0], dtype=bool)
    rows: list[tuple] = []

    def explore(node, level):
        i, j = node
        out = evaluate(x0 + i * step_min, y0 + j * step_min)
        palpated[j * (nx + 1) + i] = True
        rows.append((node, level) + out)
        if progress is not None:
            progress(len(rows), (x0 + i * step_min, y0 + j * step_min))

    for node in design:
        explore(node, 0)

    gp_model = _Model(model, design_step / step_min, math.hypot(nx, ny), nu, seed)
    max_p: list[float] = []
    expected: list[float] = []
    observed = np.full(grid.shape[0], -1, dtype=np.int64)
    history: list = []
    groups: dict = {}

    def refit() -> str | None:
        lat = np.array([r[0] for r in rows], dtype=np.float64)
        c = np.array([r[6] for r in rows], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(c) & ((c > 0) if log_criterion else True)
        if ok.sum() < 3:
            return "no_model"
        g = np.log(c[ok]) if log_criterion else c[ok]
        groups.clear()
        groups.update(material_groups(g, separation))
        if not groups["two_materials"]:
            return "one_material"
        gp_model.fit(lat[ok], g, groups)
        observed[:] = -1
        flat = (lat[ok, 1] * (nx + 1) + lat[ok, 0]).astype(np.int64)
        observed[flat] = groups["stiff"]
        return None

    while True:
        with threadpool_limits(1):
            stop_reason = refit()
            if stop_reason is not None:
                history.append((len(rows), np.zeros((ny + 1, nx + 1), dtype=bool)))
                break
            mu, sd = gp_model.latent(grid)
        level = gp_model.level
        history.append((len(rows), (mu > level).reshape(ny + 1, nx + 1)))
        p = misclassification_probability(mu, sd, level)
        open_ = ~palpated
        max_p.append(float(p[open_].max()) if open_.any() else 0.0)
        seen = observed >= 0
        wrong_seen = int(np.sum((mu[seen] > level) != (observed[seen] == 1)))
        expected.append((float(p[~seen].sum()) + wrong_seen) / p.size)
        eligible = open_ & (p > tolerance)
        if not open_.any():
            stop_reason = "exhausted"
            break
        if not eligible.any():
            stop_reason = "confident"
            break
        if expected_error is not None and expected[-1] <= expected_error:
            stop_reason = "expected_error"
            break
        if len(rows) >= max_palpations:
            stop_reason = "max_palpations"
            break
        last = np.asarray(rows[-1][0], dtype=np.float64)
        travel = np.hypot(grid[:, 0] - last[0], grid[:, 1] - last[1])
        if acquisition == "U":
            score = -u_function(mu, sd, level)
        else:
            score = straddle(mu, sd, level, beta) / gp_model.prior_std
        score = score - travel_cost * travel
        score[~eligible] = -np.inf
        k = int(np.argmax(score))
        explore((int(grid[k, 0]), int(grid[k, 1])), 1)

    extras = {"planner": "active", "model": model, "acquisition": acquisition, "stop_reason": stop_reason,
              "max_p": max_p, "expected_misclassified": expected, "expected_error": expected_error,
              "log_criterion": log_criterion, "design_step": design_step, "tolerance": tolerance,
              "travel_cost": travel_cost, "beta": beta, "separation": separation, "grid_history": history}
    if groups:
        h = groups["threshold"]
        extras.update(threshold=h, threshold_criterion=float(np.exp(h)) if log_criterion else h,
                      contrast=groups["contrast"], spread=groups["spread"])
    if stop_reason in ("no_model", "one_material"):
        def classifier(x, y):
            return np.zeros(np.shape(x), dtype=bool)
    else:
        gp, level = gp_model.gp, gp_model.level
        extras.update(gp=gp, level=level, kernel=str(gp.kernel_), y_mean=gp_model.y_mean, y_std=gp_model.y_std)

        def classifier(x, y):
            q = np.column_stack([(np.ravel(x) - x0) / step_min, (np.ravel(y) - y0) / step_min])
            with threadpool_limits(1):
                return (gp.predict(q) > level).reshape(np.shape(x))

    one = stop_reason == "one_material"
    threshold = math.nan if one or not groups else extras["threshold_criterion"]
    return result_from_rows(rows, area, step_min, design_step, math.nan, 1, [], (ny + 1, nx + 1), started,
                            classifier=classifier, extras=extras, one_material=one, threshold=threshold)
