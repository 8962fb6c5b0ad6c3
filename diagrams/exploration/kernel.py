"""Kernel search (paper Sec. 4.3.2, Algorithm 1, Figs. 4-6): adaptive multi-resolution stiffness exploration.

:func:`kernel_search` explores a rectangular area of a surface with palpation
*nodes* on nested square grids: a coarse raster first, then, around every pair
of neighbouring nodes whose stiffness criterion differs by more than ``eps``, a
*kernel* of nodes at half the spacing, recursively down to ``step_min``.

The exact rules implemented (the paper specifies them loosely)
--------------------------------------------------------------
Lattice. ``area = (x_min, x_max, y_min, y_max)`` in m; ``step_max = 2**L
step_min`` (L >= 0 an integer); both extents must be integer multiples of
``step_max``. Node positions are the lattice ``(x_min + i step_min, y_min + j
step_min)``, 0 <= i <= W / step_min, 0 <= j <= H / step_min (the *full-resolution
grid*). The grid of level l (step ``s_l = step_max / 2**l``, l = 0..L) is the
lattice points with i and j multiples of ``2**(L - l)``.

Initial nodes (GENERATE-INITIAL-NODES). The level-0 grid in a serpentine
raster: rows of increasing y; the first row runs in +x, the next in -x, and so
on. Every initial node is explored.

Criterion. ``V = c_m s1 s2 s3`` with ``c_m = 1`` and ``s_i`` the singular values of
the node's stiffness K (Eq. 18; N^3/m^3 in SI), unless ``criterion`` says
otherwise (``"K_nn"``: the normal stiffness ``n^T K n``; a callable of K). A pair
*exceeds* when ``|V_a - V_b| > eps`` (strict). A NaN never exceeds: a palpation
with no contact or over the force limit gives NaN; one that only did not
converge keeps its estimate unless ``accept_unconverged=False``.

Neighbourhood and comparisons (CHECK-THRESHOLDS). Right after a node of level l
is palpated, it is compared with each of its four axis neighbours at the
*current step* ``s_l`` -- in the order -x, -y, +x, +y (W, S, E, N) -- that has
already been explored (at any level). Each pair of lattice neighbours is thus
compared at most once: when the later of its two nodes is palpated, at that
node's step. A consequence of the rule: a pair whose later node is the coarser
one (an initial node palpated after a kernel node next to it) is never
compared -- the initial node compares only at step_max.

Kernel (ADD-KERNEL). For an exceeding pair (a, b) at step s > step_min, with ``a``
the earlier node, ``b`` the node just palpated, ``d = (b - a) / s`` and ``n = d``
turned +90 deg, the kernel is the 3 x 3 block of level-(l + 1) nodes (step h =
s / 2) centred on the midpoint ``m``, without a and b, in this order (the
encircled numbers of Fig. 4; ``a`` at (-1, 0), ``b`` at (+1, 0) in units of h
along (d, n))::

      n ^
        |   4 ----- 3 ----- 2        1  m          (0, 0)
        |   |       |       |        2  b + h n    (+1, +1)
        |   a ----- 1 ----- b  --> d 3  m + h n    ( 0, +1)
        |   |       |       |        4  a + h n    (-1, +1)
            5 ----- 6 ----- 7        5  a - h n    (-1, -1)
                                     6  m - h n    ( 0, -1)
                                     7  b - h n    (+1, -1)

Nodes outside the area or already explored are left out; the kernel is made
when its pair is reached (after the kernels of earlier pairs of the same node
have been explored), and a node explored in the meantime is skipped when its
turn comes. The comparisons inside a kernel (the uncircled numbers of Fig. 4),
if nothing else is explored around it: 1-a, 1-b; 2-b; 3-1, 3-2; 4-a, 4-3; 5-a;
6-5, 6-1; 7-6, 7-b: all 12 neighbour pairs of the 3 x 3 block, each once.
A kernel node is never a node of a coarser grid (it has an odd coordinate at
its level), so kernels only ever overlap kernels of their own level.

Order (RECURSIVE-KS, last in first out, Fig. 5). Exactly the recursion of
Algorithm 1: the queue of a level is explored node by node; after a node,
for each of its exceeding pairs in comparison order, if its step exceeds
``step_min``, the pair's kernel is explored completely (recursively) before
the next pair and before the rest of the queue. The search returns to the
coarser level when a kernel is done and ends when every initial node has been
explored.

Ratio searched ``R_s`` = nodes palpated / nodes of the full-resolution grid.
Fig. 6's ``R_g`` = full-resolution neighbour pairs (4-neighbourhood, at step_min)
whose criterion change exceeds eps / all such pairs (:func:`ratio_gradients`).

The field
---------
``field`` is a ``palpate.plants.Tissue`` -- each node is palpated physically by
``palpate`` (default: a :class:`palpate.diagrams.exploration.palpation.Palpator` of that
tissue, one compiled diagram reused for every node) at the surface point above
(x, y) along the surface normal there -- or a plain function ``f(x, y)`` of
positions in m returning V (a scalar) or K (3 x 3, N/m): fast, for studies like
Fig. 6.

Placement. By default a node is placed on the tissue's own HeightMap (the true
height, along the true normal: ground-truth placement). ``surface=`` places it
on an estimate instead: any object with ``height(x, y)`` (m) and ``normal(x, y)``
(a unit 3-vector), such as the fitted surface of a shape scan
(:class:`palpate.diagrams.exploration.pipeline.SurfaceEstimate`); then the
search reads nothing of the tissue's geometry. The area must lie inside the
tissue's maps (``Tissue.bounds``): a node off them would be palpated where the
maps extrapolate, so the search refuses the area before it palpates anything.

Criterion values. A function field is evaluated exactly, so a value that is not
finite, or a V or K_nn that is not positive, is an error in the field: the
search raises a ValueError naming the node (x, y) and the value. A physical
palpation that fails (no contact, the force limit) gives NaN and is flagged in
``failed``; one that succeeds with a criterion that is not finite, or a V or
K_nn that is not positive, raises like a function field's.

One material or two. After the search, the nodes' finite criterion values
(their logarithm for V and K_nn) are split by
:func:`~palpate.diagrams.exploration.criteria.material_groups`: two materials
when the gap between the two groups exceeds what the scatter of the estimates
within a group explains (the means D apart by more than 6 robust within-group
spreads s_w, or a clean gap of more than 3 s_w). Otherwise ``one_material`` is
True, ``threshold`` NaN and ``is_stiff`` False everywhere; with two materials
``threshold`` is the two-means threshold of the criterion values (not their
logarithm) that ``is_stiff`` compares with.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Callable

import numpy as np

from palpate.blocks.checks import non_negative, positive

from palpate.plants.tissue import Tissue

from .areas import area_within, checked_area
from .criteria import material_groups, stiffness_volume, two_means_threshold
from .palpation import Palpator

__all__ = [
    "kernel_search",
    "KernelSearchResult",
    "KERNEL_OFFSETS",
    "COMPARISON_ORDER",
    "stiffness_volume",
    "ratio_gradients",
    "random_criterion_field",
    "fig6_study",
    "plot_fig6",
    "plot_kernel_search",
]

KERNEL_OFFSETS = ((0, 0), (1, 1), (0, 1), (-1, 1), (-1, -1), (0, -1), (1, -1))
"""Kernel node order as (alpha, beta): position ``m + alpha h d + beta h n`` (see the module docstring)."""
COMPARISON_ORDER = ((-1, 0), (0, -1), (1, 0), (0, 1))
"""Neighbour comparison order: -x, -y, +x, +y (W, S, E, N), at the current step."""


@dataclass
class KernelSearchResult:
    """Every explored node, in exploration order, and the search's parameters.

    Arrays (n = number of nodes palpated): ``positions`` (n, 2) m; ``lattice`` (n, 2)
    integer indices on the full-resolution grid; ``levels`` (n,) 0 = initial;
    ``steps`` (n,) the node's step, m; ``K``, ``B``, ``M`` (n, 3, 3) (NaN when the field
    gives only V); ``V`` (n,) Eq. (18); ``criterion`` (n,) the value compared;
    ``failed`` (n,) bool and ``status`` (n strings: the palpation's status, "ok" or
    "failed" for a function field); ``durations`` (n,) simulated s per palpation (0 for a
    function field); ``points`` (n, 3) the palpated surface points; ``pairs``
    (exceeding pairs as (earlier node, later node, level), in order of detection,
    whether or not a kernel followed).

    ``one_material``: the search's nodes show one material (module docstring); then
    ``threshold`` is NaN and ``is_stiff`` False everywhere. ``is_stiff(x, y)`` classifies
    points by the planner's own rule: ``classifier`` when set (the active search stores its
    Gaussian-process classifier there), else the kernel search's: ``threshold``, the
    two-means threshold of the palpated nodes' criterion
    (:func:`~palpate.diagrams.exploration.criteria.two_means_threshold`, NaNs left out),
    and the label of the nearest palpated node with a finite criterion (stiffer where
    its criterion exceeds the threshold). ``extras``: planner-specific results (the
    active search's level, Gaussian process and stop reason).
    """

    area: tuple
    step_min: float
    step_max: float
    eps: float
    levels_total: int
    positions: np.ndarray
    lattice: np.ndarray
    levels: np.ndarray
    K: np.ndarray
    B: np.ndarray
    M: np.ndarray
    V: np.ndarray
    criterion: np.ndarray
    failed: np.ndarray
    durations: np.ndarray
    points: np.ndarray
    pairs: list
    grid_shape: tuple
    wall_time: float = 0.0
    details: list = dc_field(default_factory=list)
    status: list = dc_field(default_factory=list)
    classifier: Callable | None = None
    extras: dict = dc_field(default_factory=dict)
    one_material: bool = False
    threshold: float = math.nan

    def is_stiff(self, x, y) -> np.ndarray:
        """True where the stiffer material is at (x, y) m, by the planner's classifier (class docstring), vectorized."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        if self.one_material:
            return np.zeros(x.shape, dtype=bool)
        if self.classifier is not None:
            return np.asarray(self.classifier(x, y), dtype=bool).reshape(x.shape)
        from scipy.spatial import cKDTree
        ok = np.isfinite(self.criterion)
        if not ok.any():
            raise ValueError("is_stiff needs at least one palpated node with a finite criterion")
        values = self.criterion[ok]
        t = self.threshold if math.isfinite(self.threshold) else two_means_threshold(values)
        nearest = cKDTree(self.positions[ok]).query(np.column_stack([x.ravel(), y.ravel()]))[1]
        return (values[nearest] > t).reshape(x.shape)

    @property
    def n_nodes(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_full(self) -> int:
        """Nodes of the full-resolution grid (at step_min)."""
        return int(self.grid_shape[0] * self.grid_shape[1])

    @property
    def ratio_searched(self) -> float:
        """``R_s`` = nodes palpated / nodes of the full-resolution grid."""
        return self.n_nodes / self.n_full

    @property
    def steps(self) -> np.ndarray:
        return self.step_max / 2.0 ** self.levels

    @property
    def simulated_time(self) -> float:
        """Total simulated palpation time, s."""
        return float(np.sum(self.durations))

    def full_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) axes of the full-resolution grid, m."""
        x0, _, y0, _ = self.area
        nx, ny = self.grid_shape[1], self.grid_shape[0]
        return x0 + self.step_min * np.arange(nx), y0 + self.step_min * np.arange(ny)

    def summary(self) -> str:
        return (f"{self.n_nodes} nodes of {self.n_full} (R_s = {self.ratio_searched:.3f}), "
                f"levels {np.bincount(self.levels, minlength=self.levels_total + 1).tolist()}, "
                f"{int(self.failed.sum())} failed, {len(self.pairs)} exceeding pairs")


# ----------------------------------------------------------------------------
# validation


def _levels(step_min: float, step_max: float) -> int:
    ratio = step_max / step_min
    L = round(math.log2(ratio)) if ratio >= 1 else -1
    if L < 0 or abs(ratio - 2.0 ** L) > 1e-9 * ratio:
        raise ValueError(
            f"step_max must be step_min times a power of two (step_max = 2^i step_min, i = 0, 1, 2, ...); "
            f"got step_max / step_min = {step_max:g} / {step_min:g} = {ratio:g}"
        )
    return int(L)


def grid_counts(area, step_max: float, step_min: float):
    """``(area, nx, ny)``: the checked area (m) and its intervals of ``step_min`` along x and y; ValueError
    unless its extents are whole multiples of ``step_max``."""
    vals = checked_area(area)
    x0, x1, y0, y1 = vals
    counts = []
    for name, extent in (("width x_max - x_min", x1 - x0), ("height y_max - y_min", y1 - y0)):
        n = extent / step_max
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ValueError(f"area {name} = {extent:g} m is not an integer multiple of step_max = {step_max:g} m")
        counts.append(int(round(extent / step_min)))
    return vals, counts[0], counts[1]


def _criterion_fn(criterion):
    if callable(criterion):
        return criterion
    if criterion == "V":
        return stiffness_volume
    if criterion == "K_nn":
        return None  # handled with the node's normal
    raise ValueError(f"criterion must be 'V', 'K_nn' or a callable of K (3x3), got {criterion!r}")


# ----------------------------------------------------------------------------
# the search


class _Evaluator:
    """Turns the field into (K, B, M, V, criterion, failed, duration, point, detail) per node."""

    def __init__(self, field, palpate, criterion, accept_unconverged, surface=None):
        self.accept_unconverged = bool(accept_unconverged)
        self.criterion = criterion
        self.crit_fn = _criterion_fn(criterion)
        self.tissue = field if isinstance(field, Tissue) else None
        if self.tissue is not None:
            if palpate is None:
                palpate = Palpator(field)
            if not callable(palpate):
                raise ValueError(f"palpate must be callable as palpate(point, normal), got {palpate!r}")
            self.palpate = palpate
            if surface is not None and not (callable(getattr(surface, "height", None))
                                            and callable(getattr(surface, "normal", None))):
                raise ValueError(f"surface must have height(x, y) and normal(x, y) methods (an estimated "
                                 f"surface), got {type(surface).__name__}")
            self.surface = field.surface if surface is None else surface
        elif callable(field):
            if surface is not None:
                raise ValueError("surface is only used with a plants.Tissue field (it places the palpations)")
            if palpate is not None:
                raise ValueError("palpate is only used with a plants.Tissue field; a function field is evaluated directly")
            self.fn = field
        else:
            raise ValueError(f"field must be a plants.Tissue or a function f(x, y) returning V or K, got {type(field).__name__}")

    def __call__(self, x: float, y: float):
        nan33 = np.full((3, 3), np.nan)
        if self.tissue is not None:
            surface = self.surface
            z = float(np.asarray(surface.height(x, y)).reshape(-1)[0])
            normal = np.asarray(surface.normal(x, y), dtype=np.float64).reshape(3)
            point = np.array([x, y, z])
            r = self.palpate(point, normal)
            K, B, M = (np.asarray(getattr(r, n), dtype=np.float64).reshape(3, 3) for n in "KBM")
            failed = bool(r.failed)
            status = str(getattr(r, "status", "failed" if failed else "ok"))
            usable = not failed or (self.accept_unconverged and status == "no convergence")
            V = stiffness_volume(K) if usable else math.nan
            crit = self._crit(K, V, normal, not usable)
            if usable:
                self._check_value(x, y, crit, self._criterion_name(), f"the palpation there ({status})")
            return K, B, M, V, crit, failed, float(r.duration), point, r, status
        value = np.asarray(self.fn(x, y), dtype=np.float64)
        point = np.array([x, y, 0.0])
        if value.size == 1:
            if callable(self.criterion) or self.criterion != "V":
                raise ValueError(f"criterion {self.criterion!r} needs a field that returns K (3x3); this field returns a scalar V")
            V = float(value.reshape(-1)[0])
            self._check_value(x, y, V, "V")
            return nan33, nan33, nan33, V, V, False, 0.0, point, None, "ok"
        if value.shape != (3, 3):
            raise ValueError(f"field(x, y) must return a scalar V or a 3x3 K, got shape {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"field({x:g}, {y:g}) (the node at x = {x:g} m, y = {y:g} m) returned a K that is not "
                             f"finite: {value.tolist()}")
        V = stiffness_volume(value)
        crit = self._crit(value, V, np.array([0.0, 0.0, 1.0]), False)
        self._check_value(x, y, crit, self._criterion_name())
        return value, nan33, nan33, V, crit, False, 0.0, point, None, "ok"

    def _criterion_name(self) -> str:
        return self.criterion if isinstance(self.criterion, str) else "the criterion"

    def _check_value(self, x, y, value, name, source=None):
        """ValueError naming the node unless ``value`` is finite (and positive for V and K_nn)."""
        positive_only = not callable(self.criterion) or name == "V"
        if math.isfinite(value) and (value > 0 or not positive_only):
            return
        what = "finite and positive" if positive_only else "finite"
        src = source or f"field({x:g}, {y:g})"
        raise ValueError(f"{src} gave {name} = {value!r} at the node x = {x:g} m, y = {y:g} m: the criterion must "
                         f"be {what}")

    def _crit(self, K, V, normal, failed):
        if failed:
            return math.nan
        if self.crit_fn is stiffness_volume:
            return V
        if self.crit_fn is None:
            return float(normal @ K @ normal)
        return float(self.crit_fn(K))


def kernel_search(field, area, step_min: float, step_max: float, eps: float, palpate=None, *,
                  criterion="V", accept_unconverged: bool = True,
                  progress: Callable | None = None, surface=None) -> KernelSearchResult:
    """Algorithm 1: explore ``area`` with kernels of nodes where the criterion changes by more than ``eps``.

    Args:
        field: a ``palpate.plants.Tissue`` (each node palpated physically) or a function
            ``f(x, y)`` (m) returning V ((N/m)^3) or K (3x3, N/m).
        area: ``(x_min, x_max, y_min, y_max)`` in m, extents multiples of step_max.
        step_min, step_max: finest and initial node spacing, m; step_max = 2^i step_min.
        eps: threshold on the change of the criterion between neighbours (>= 0;
            (N/m)^3 for V: the paper's 90 N^3/mm^3 is 9e10 N^3/m^3).
        palpate: for a Tissue, ``palpate(point (3,), normal (3,))`` returning an
            object with K, B, M (3x3), ``failed`` and ``duration`` (default: a
            :class:`~palpate.diagrams.exploration.palpation.Palpator` of the tissue).
        criterion: ``"V"`` (Eq. 18, default), ``"K_nn"`` (normal stiffness, N/m) or a
            callable of K giving the compared scalar.
        accept_unconverged: a palpation that failed only by *no convergence* still
            gives its estimate (at the time limit) to the comparisons (default True;
            it stays flagged in ``failed`` and ``status``). No contact and the force
            limit always give NaN (never exceeding).
        progress: optional callback ``progress(n_done, node_xy)`` after each node.
        surface: for a Tissue, where the nodes are placed: an object with ``height(x, y)``
            (m) and ``normal(x, y)`` (unit 3-vector), e.g. an estimated surface (default
            None: the tissue's own HeightMap, ground-truth placement).

    Returns: a :class:`KernelSearchResult`; the exact rules are in the module docstring.
    Raises ValueError naming the bad argument.
    """
    step_min = positive("step_min (m)", step_min)
    step_max = positive("step_max (m)", step_max)
    L = _levels(step_min, step_max)
    area, nx, ny = grid_counts(area, step_max, step_min)
    if isinstance(field, Tissue):
        area_within(area, field.bounds, "the tissue's maps (Tissue.bounds)")
    eps = non_negative("eps (the threshold on |change of V|)", eps, allow_inf=True)
    evaluate = _Evaluator(field, palpate, criterion, accept_unconverged, surface)
    x0, _, y0, _ = area
    started = time.perf_counter()

    explored: dict[tuple[int, int], int] = {}
    rows: list[tuple] = []
    pairs: list[tuple[int, int, int]] = []

    def spacing(level: int) -> int:
        return 2 ** (L - level)

    def inside(i: int, j: int) -> bool:
        return 0 <= i <= nx and 0 <= j <= ny

    def explore(node, level):
        i, j = node
        x, y = x0 + i * step_min, y0 + j * step_min
        out = evaluate(x, y)
        explored[node] = len(rows)
        rows.append((node, level) + out)
        if progress is not None:
            progress(len(rows), (x, y))

    def check(node, level):
        d = spacing(level)
        crit = rows[explored[node]][6]
        found = []
        for dx, dy in COMPARISON_ORDER:
            other = (node[0] + dx * d, node[1] + dy * d)
            if other in explored:
                c_other = rows[explored[other]][6]
                if abs(crit - c_other) > eps:  # False for NaN
                    found.append(other)
                    pairs.append((explored[other], explored[node], level))
        return found

    def kernel(a, b, level):
        d = spacing(level)
        h = d // 2
        ux, uy = (b[0] - a[0]) // d, (b[1] - a[1]) // d
        nxu, nyu = -uy, ux
        mx, my = (a[0] + b[0]) // 2, (a[1] + b[1]) // 2
        nodes = []
        for al, be in KERNEL_OFFSETS:
            q = (mx + (al * ux + be * nxu) * h, my + (al * uy + be * nyu) * h)
            if inside(*q) and q not in explored:
                nodes.append(q)
        return nodes

    def recursive(queue, level):
        for node in queue:
            if node in explored:
                continue
            explore(node, level)
            exceeding = check(node, level)
            if level < L:
                for other in exceeding:
                    recursive(kernel(other, node, level), level + 1)

    d0 = spacing(0)
    initial = []
    for r, j in enumerate(range(0, ny + 1, d0)):
        cols = list(range(0, nx + 1, d0))
        initial += [(i, j) for i in (cols if r % 2 == 0 else cols[::-1])]
    recursive(initial, 0)

    one, threshold = _materials(np.array([r[6] for r in rows], dtype=np.float64), not callable(criterion))
    return result_from_rows(rows, area, step_min, step_max, eps, L, pairs, (ny + 1, nx + 1), started,
                            one_material=one, threshold=threshold)


def _materials(criterion: np.ndarray, positive: bool) -> tuple[bool, float]:
    """``(one_material, threshold)`` of a search's criterion values (module docstring: one material or two)."""
    c = criterion[np.isfinite(criterion)]
    if c.size == 0:
        return False, math.nan
    groups = material_groups(np.log(c) if positive else c)
    if not groups["two_materials"]:
        return True, math.nan
    return False, two_means_threshold(c)


def result_from_rows(rows, area, step_min: float, step_max: float, eps: float, levels_total: int, pairs,
                     grid_shape, started: float, **extra) -> KernelSearchResult:
    """A :class:`KernelSearchResult` from per-node rows ``(lattice (i, j), level) + the evaluator's
    tuple`` in exploration order; ``started`` is the ``time.perf_counter()`` of the search's start and
    ``extra`` further fields (``classifier``, ``extras``)."""
    n = len(rows)
    x0, _, y0, _ = area
    lattice = np.array([r[0] for r in rows], dtype=np.int64).reshape(n, 2)
    return KernelSearchResult(
        area=area, step_min=step_min, step_max=step_max, eps=eps, levels_total=levels_total,
        positions=np.column_stack([x0 + lattice[:, 0] * step_min, y0 + lattice[:, 1] * step_min]),
        lattice=lattice,
        levels=np.array([r[1] for r in rows], dtype=np.int64),
        K=np.array([r[2] for r in rows]).reshape(n, 3, 3),
        B=np.array([r[3] for r in rows]).reshape(n, 3, 3),
        M=np.array([r[4] for r in rows]).reshape(n, 3, 3),
        V=np.array([r[5] for r in rows], dtype=np.float64),
        criterion=np.array([r[6] for r in rows], dtype=np.float64),
        failed=np.array([r[7] for r in rows], dtype=bool),
        durations=np.array([r[8] for r in rows], dtype=np.float64),
        points=np.array([r[9] for r in rows]).reshape(n, 3),
        pairs=list(pairs),
        grid_shape=tuple(grid_shape),
        wall_time=time.perf_counter() - started,
        details=[r[10] for r in rows],
        status=[r[11] for r in rows],
        **extra,
    )


# ----------------------------------------------------------------------------
# Fig. 6: efficiency on random criterion fields


def ratio_gradients(values: np.ndarray, eps: float) -> float:
    """``R_g``: the fraction of 4-neighbour pairs of the grid ``values`` (ny, nx) with ``|change| > eps``."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.size < 2:
        raise ValueError(f"values must be a 2-D grid with at least two nodes, got shape {v.shape}")
    dx = np.abs(np.diff(v, axis=1)).ravel()
    dy = np.abs(np.diff(v, axis=0)).ravel()
    diffs = np.concatenate([dx, dy])
    return float(np.mean(diffs > eps))


def random_criterion_field(area, step: float, mean: float = 1.0, std: float = 0.1, seed: int = 0):
    """A criterion V on the grid of ``step`` over ``area``: ``mean + N(0, std^2)`` i.i.d. per node.

    Returns ``(f, values)``: ``f(x, y)`` gives the value of the nearest grid node,
    ``values`` the (ny, nx) grid (rows along y). Any coarser grid of the same
    lattice samples the same values.
    """
    (x0, _, y0, _), nx, ny = grid_counts(area, step, step)
    rng = np.random.default_rng(seed)
    values = mean + std * rng.standard_normal((ny + 1, nx + 1))

    def f(x, y):
        i = int(round((x - x0) / step))
        j = int(round((y - y0) / step))
        return values[j, i]

    return f, values


@dataclass
class Fig6Row:
    step_min: float
    step_max: float
    eps: float
    seed: int
    R_g: float
    R_s: float
    n_nodes: int


def fig6_study(area=(0.0, 64.0, 0.0, 64.0), step_max: float = 16.0, step_mins=(1.0, 2.0, 4.0),
               eps_over_std=None, mean: float = 1.0, std: float = 0.1, seeds=(0, 1, 2)) -> list[Fig6Row]:
    """Sweep eps and step_min on random criterion fields (Fig. 6); one row per run.

    The field is i.i.d. ``mean + N(0, std^2)`` on the finest lattice (the smallest
    step_min); a coarser step_min searches the same values on its sub-lattice,
    and R_g is computed on the pairs of its own full-resolution grid. ``eps`` runs
    over ``eps_over_std * std`` (default 0.05 to 6 std, log-spaced). Units are
    arbitrary (lengths and V in any consistent unit).
    """
    if eps_over_std is None:
        eps_over_std = np.geomspace(0.05, 6.0, 16)
    finest = min(step_mins)
    rows = []
    for seed in seeds:
        f, values = random_criterion_field(area, finest, mean, std, seed)
        for step_min in step_mins:
            stride = int(round(step_min / finest))
            sub = values[::stride, ::stride]
            for e in eps_over_std:
                eps = float(e) * std
                res = kernel_search(f, area, step_min, step_max, eps)
                rows.append(Fig6Row(step_min, step_max, eps, seed, ratio_gradients(sub, eps), res.ratio_searched, res.n_nodes))
    return rows


def plot_fig6(rows, path=None, title="Fig. 6: kernel search efficiency on random criterion fields"):
    """R_s against R_g, one series per step_min; saves to ``path`` when given. Returns the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.5))
    for step_min in sorted({r.step_min for r in rows}):
        sel = [r for r in rows if r.step_min == step_min]
        ax.scatter([r.R_g for r in sel], [r.R_s for r in sel], s=14,
                   label=f"step_min = {step_min:g}, step_max = {sel[0].step_max:g} (grid units)")
    ax.set_xlabel("$R_g$: neighbour pairs at full resolution with $|\\Delta V| > \\epsilon$")
    ax.set_ylabel("$R_s$: nodes palpated / full-resolution nodes")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig


# ----------------------------------------------------------------------------
# the picture of Figs. 4 and 5


def plot_kernel_search(result: KernelSearchResult, ax=None, values=None, numbers_on=True, title=None,
                       unit: float = 1.0, unit_label: str = "m"):
    """Nodes in exploration order (numbers), path, level (marker size) and exceeding pairs (red)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    pos = result.positions / unit
    if values is not None:
        extent = np.array(result.area) / unit
        ax.imshow(values, origin="lower", extent=extent, cmap="Greys", alpha=0.35, interpolation="nearest")
    ax.plot(pos[:, 0], pos[:, 1], "-", color="0.6", lw=0.8, zorder=1)
    for a, b, _ in result.pairs:
        ax.plot(pos[[a, b], 0], pos[[a, b], 1], "-", color="tab:red", lw=2.0, alpha=0.6, zorder=2)
    sizes = {0: 160, 1: 110, 2: 75, 3: 50}
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown"]
    for lev in range(result.levels_total + 1):
        sel = result.levels == lev
        ax.scatter(pos[sel, 0], pos[sel, 1], s=sizes.get(lev, 30), facecolor="white",
                   edgecolor=colors[lev % len(colors)], lw=1.6, zorder=3,
                   label=f"level {lev} (step {result.step_max / 2 ** lev / unit:g} {unit_label})")
    if numbers_on:
        for k, (x, y) in enumerate(pos):
            ax.text(x, y, str(k + 1), ha="center", va="center", fontsize=7, zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{unit_label}]")
    ax.set_ylabel(f"y [{unit_label}]")
    if title:
        ax.set_title(title, fontsize=10)
    return ax
