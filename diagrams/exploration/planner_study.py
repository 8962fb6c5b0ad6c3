"""The active-palpation study: full raster, kernel search and the active planner on three phantoms.

:func:`active_study` runs, on each phantom (default: the Fig. 11 two-material phantom,
one round stiff inclusion, two inclusions; ``palpate.plants.phantoms``), three planners
over the phantom's 16 x 16 mm ``bounds`` at ``step_min`` (1 mm: 289 grid nodes):

* ``"raster"``: every grid node, ``kernel_search`` with ``step_max = step_min``;
* ``"kernel"``: the kernel search as in ``stiffness_map.fig11_study`` -- step_max 4 mm,
  criterion V, ``eps = eps_fraction (V_hard - V_soft)`` of the materials' isotropic
  tensors (``stiffness_map.volume_contrast``);
* ``"active"``: :func:`~palpate.diagrams.exploration.active.active_search` with
  its defaults (criterion V); ``"active_criterion"`` (optional) the same planner with
  ``model="criterion"``.

Two modes, the same for every planner:

* ``"function"`` (several seeds): the field is ``stiffness_map.phantom_field`` of the
  tensor phantom (diag(2/3 k, 2/3 k, k)) with every entry multiplied by ``1 + N(0,
  relative_noise^2)``, one row per (relative_noise, seed); the seed sets the noise (and
  the active planner's restarts). A palpation takes ``palpation_time`` s of simulated time.
* ``"physical"``: the scalar phantom as a ``palpate.plants.Tissue`` (``phantom_tissue``),
  each node palpated by one compiled
  :class:`~palpate.diagrams.exploration.palpation.Palpator` (sensor seed ``seed``); the
  time is each palpation's simulated duration.

Scores, the same for every planner: ``misclassified`` = the grid nodes where
``result.is_stiff`` (the planner's own classifier) differs from ``phantom.is_hard``,
over the ``step_min`` grid of ``bounds``. Moves: the probe travels in straight lines
between consecutive palpated nodes (in the planner's order, from the first node) at
``move_speed`` (default ``MOVE_SPEED``, 5 mm/s: the rig's touch-down speed in
:func:`~palpate.diagrams.exploration.pipeline.explore`); ``simulated_s`` = the palpations'
time plus the moves'. Histories (for the figure): the misclassified nodes after each
palpation -- for the raster and the kernel search their classifier on the first n
nodes (two-means threshold of those nodes, nearest of them); for the active planner its Gaussian-process classifier each time it
was fitted (``extras["grid_history"]``), from the end of the design on.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from palpate.blocks.checks import positive

from palpate.plants.phantoms import round_inclusion_phantom, stiffness_phantom, two_inclusion_phantom

from .active import active_search
from .kernel import KernelSearchResult, kernel_search
from .stiffness_map import MM, phantom_field, phantom_tissue, two_means_threshold, volume_contrast

__all__ = [
    "ActiveStudyRow", "active_study", "active_study_table", "active_study_summary", "plot_active_study",
    "travel_length", "misclassified_history", "MOVE_SPEED", "NOMINAL_PALPATION_TIME", "STUDY_PHANTOMS",
    "PLANNERS",
]

MOVE_SPEED = 5.0 * MM
"""Probe speed between palpations, m/s."""
NOMINAL_PALPATION_TIME = 3.7
"""Simulated s per palpation on a function field: the mean duration of the default Palpator's
palpations of the Fig. 11 phantom (3.69 s over the full raster)."""
STUDY_PHANTOMS = {
    "Fig. 11 two materials": stiffness_phantom,
    "round inclusion": round_inclusion_phantom,
    "two inclusions": two_inclusion_phantom,
}
"""Name -> factory ``f(tensor=bool)`` of the study's phantoms."""
PLANNERS = ("raster", "kernel", "active", "active_criterion")
_LABELS = {"raster": "full raster", "kernel": "kernel search", "active": "active (GP, boundary model)",
           "active_criterion": "active (GP over log V)"}
_COLOURS = {"raster": "0.45", "kernel": "tab:blue", "active": "tab:red", "active_criterion": "tab:orange"}


@dataclass
class ActiveStudyRow:
    """One run. Counts of grid nodes; rates are fractions of the grid; times in s; lengths in m.

    ``history_n`` (k,) palpations so far, ``history_misclassified`` (k,) misclassified grid nodes
    then, ``history_time`` (k,) simulated s then (palpations and moves); ``result`` the
    planner's :class:`~palpate.diagrams.exploration.kernel.KernelSearchResult`.
    """

    phantom: str
    planner: str
    mode: str
    relative_noise: float
    seed: int
    n_palpated: int
    n_grid: int
    misclassified: int
    palpation_s: float
    travel_m: float
    move_s: float
    stop_reason: str
    wall_s: float
    history_n: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    history_misclassified: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    history_time: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    result: KernelSearchResult | None = field(repr=False, default=None)

    @property
    def ratio_palpated(self) -> float:
        return self.n_palpated / self.n_grid

    @property
    def misclassified_rate(self) -> float:
        return self.misclassified / self.n_grid

    @property
    def simulated_s(self) -> float:
        """Palpations plus moves, s."""
        return self.palpation_s + self.move_s


def travel_length(result: KernelSearchResult) -> float:
    """Straight-line path (m) through the palpated nodes in their order, from the first."""
    pos = np.asarray(result.positions, dtype=np.float64)
    return float(np.sum(np.hypot(*np.diff(pos, axis=0).T))) if len(pos) > 1 else 0.0


def _grid_nodes(result: KernelSearchResult):
    gx, gy = result.full_grid()
    return np.meshgrid(gx, gy)


def misclassified_history(result: KernelSearchResult, truth: np.ndarray):
    """``(n, misclassified)`` arrays after each palpation (module docstring), ``truth`` the grid's (ny, nx) bools."""
    if result.extras.get("planner") == "active":
        hist = result.extras["grid_history"]
        return (np.array([n for n, _ in hist], dtype=np.int64),
                np.array([int(np.sum(stiff != truth)) for _, stiff in hist], dtype=np.int64))
    from scipy.spatial import cKDTree

    qx, qy = _grid_nodes(result)
    q = np.column_stack([qx.ravel(), qy.ravel()])
    ns, wrong = [], []
    for n in range(1, result.n_nodes + 1):
        crit = result.criterion[:n]
        ok = np.isfinite(crit)
        if not ok.any():
            continue
        vals = crit[ok]
        nearest = cKDTree(result.positions[:n][ok]).query(q)[1]
        stiff = (vals[nearest] > two_means_threshold(vals)).reshape(truth.shape)
        ns.append(n)
        wrong.append(int(np.sum(stiff != truth)))
    return np.array(ns, dtype=np.int64), np.array(wrong, dtype=np.int64)


def _row(name, planner, mode, noise, seed, result, phantom, move_speed, palpation_time, wall):
    qx, qy = _grid_nodes(result)
    truth = np.asarray(phantom.is_hard(qx, qy), dtype=bool)
    wrong = int(np.sum(result.is_stiff(qx, qy) != truth))
    per_node = result.durations if mode == "physical" else np.full(result.n_nodes, palpation_time)
    steps = np.r_[0.0, np.hypot(*np.diff(result.positions, axis=0).T)] if result.n_nodes else np.zeros(0)
    elapsed = np.cumsum(per_node) + np.cumsum(steps) / move_speed
    hn, hw = misclassified_history(result, truth)
    travel = travel_length(result)
    return ActiveStudyRow(name, planner, mode, float(noise), int(seed), result.n_nodes, result.n_full, wrong,
                          float(np.sum(per_node)), travel, travel / move_speed,
                          str(result.extras.get("stop_reason", "complete")), wall,
                          hn, hw, elapsed[hn - 1] if len(hn) else np.zeros(0), result)


def active_study(phantoms=None, seeds=(0, 1, 2, 3, 4), relative_noise=(0.05, 0.1), physical: bool = True,
                 physical_phantoms=None, planners=("raster", "kernel", "active"), step_min: float = 1.0 * MM,
                 step_max: float = 4.0 * MM, eps_fraction: float = 0.5, move_speed: float = MOVE_SPEED,
                 palpation_time: float = NOMINAL_PALPATION_TIME, progress=None,
                 active_options: dict | None = None) -> list[ActiveStudyRow]:
    """Run the study (module docstring); one :class:`ActiveStudyRow` per planner and run.

    phantoms: name -> factory ``f(tensor=bool)`` (default ``STUDY_PHANTOMS``). seeds,
    relative_noise: the function-field runs (every combination; empty: none). physical:
    also palpate ``physical_phantoms`` (names; default every phantom) physically, seed
    0. planners: a subset of ``PLANNERS``. step_min, step_max: m. eps_fraction: the
    kernel search's eps as a fraction of the V contrast. move_speed: m/s.
    palpation_time: s per palpation on a function field. progress: optional
    ``progress(row)`` after each run. active_options: extra keyword arguments of
    ``active_search`` for both active planners (default none: its defaults).
    """
    phantoms = dict(STUDY_PHANTOMS if phantoms is None else phantoms)
    if not phantoms:
        raise ValueError("phantoms must name at least one phantom factory")
    bad = [p for p in planners if p not in PLANNERS]
    if bad or not planners:
        raise ValueError(f"planners must be a non-empty subset of {PLANNERS}, got {planners!r}")
    move_speed = positive("move_speed (m/s)", move_speed)
    palpation_time = positive("palpation_time (s)", palpation_time)
    eps_fraction = positive("eps_fraction", eps_fraction)
    for r in relative_noise:
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r >= 0):
            raise ValueError(f"relative_noise must hold numbers >= 0, got {relative_noise!r}")
    physical_phantoms = list(phantoms) if physical_phantoms is None else list(physical_phantoms)
    unknown = [p for p in physical_phantoms if p not in phantoms]
    if unknown:
        raise ValueError(f"physical_phantoms: unknown phantoms {unknown}; known {list(phantoms)}")
    rows: list[ActiveStudyRow] = []

    def run(planner, field_, area, eps, palpator, seed):
        if planner == "raster":
            return kernel_search(field_, area, step_min, step_min, eps, palpator, criterion="V")
        if planner == "kernel":
            return kernel_search(field_, area, step_min, step_max, eps, palpator, criterion="V")
        model = "criterion" if planner == "active_criterion" else "boundary"
        return active_search(field_, area, step_min, palpator, criterion="V", model=model, seed=seed,
                             **dict(active_options or {}))

    def record(name, planner, mode, noise, seed, phantom, field_, eps, palpator):
        started = time.perf_counter()
        result = run(planner, field_, phantom.bounds, eps, palpator, seed)
        row = _row(name, planner, mode, noise, seed, result, phantom, move_speed, palpation_time,
                   time.perf_counter() - started)
        rows.append(row)
        if progress is not None:
            progress(row)

    for name, factory in phantoms.items():
        tensor = factory(tensor=True)
        v_hard, v_soft = volume_contrast(tensor)
        eps = eps_fraction * (v_hard - v_soft)
        for noise in relative_noise:
            for seed in seeds:
                for planner in planners:
                    record(name, planner, "function", noise, seed, tensor, phantom_field(tensor, noise, seed), eps,
                           None)
        if physical and name in physical_phantoms:
            from .palpation import Palpator

            scalar = factory(tensor=False)
            tissue = phantom_tissue(scalar)
            palpator = Palpator(tissue, seed=0)
            for planner in planners:
                record(name, planner, "physical", 0.0, 0, scalar, tissue, eps, palpator)
    return rows


def _groups(rows):
    out: dict = {}
    for r in rows:
        out.setdefault((r.phantom, r.mode, r.planner), []).append(r)
    return out


def active_study_table(rows) -> str:
    """A markdown table: per phantom, mode and planner, the runs' mean (min-max) misclassified %,
    palpated %, simulated time (s, palpations + moves) and travel (mm)."""

    def stat(values, fmt):
        v = np.asarray(values, dtype=np.float64)
        if v.size == 1 or np.ptp(v) == 0:
            return format(v.mean(), fmt)
        return f"{format(v.mean(), fmt)} ({format(v.min(), fmt)}-{format(v.max(), fmt)})"

    lines = ["| phantom | mode | planner | runs | misclassified % | palpated % | simulated s | of which moves s "
             "| travel mm | stop |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for (phantom, mode, planner), sel in _groups(rows).items():
        stops = sorted({r.stop_reason for r in sel})
        lines.append(
            f"| {phantom} | {mode} | {_LABELS.get(planner, planner)} | {len(sel)} "
            f"| {stat([100 * r.misclassified_rate for r in sel], '.2f')} "
            f"| {stat([100 * r.ratio_palpated for r in sel], '.1f')} "
            f"| {stat([r.simulated_s for r in sel], '.0f')} | {stat([r.move_s for r in sel], '.0f')} "
            f"| {stat([r.travel_m / MM for r in sel], '.0f')} | {', '.join(stops)} |")
    return "\n".join(lines)


def active_study_summary(rows, phantom: str = "Fig. 11 two materials") -> dict:
    """``active.ratio_searched``, ``active.misclassified_rate``, ``active.simulated_s`` of the active
    planner's run on ``phantom``: the physical run if there is one, else the mean of the function runs."""
    sel = [r for r in rows if r.planner == "active" and r.phantom == phantom and r.mode == "physical"]
    sel = sel or [r for r in rows if r.planner == "active" and r.phantom == phantom]
    if not sel:
        raise ValueError(f"rows hold no active-planner run on {phantom!r}")
    return {"active.ratio_searched": float(np.mean([r.ratio_palpated for r in sel])),
            "active.misclassified_rate": float(np.mean([r.misclassified_rate for r in sel])),
            "active.simulated_s": float(np.mean([r.simulated_s for r in sel]))}


def _boundary(ax, phantom, area, unit=MM):
    x0, x1, y0, y1 = area
    gx = np.linspace(x0, x1, 321)
    gy = np.linspace(y0, y1, 321)
    qx, qy = np.meshgrid(gx, gy)
    ax.contour(gx / unit, gy / unit, np.asarray(phantom.is_hard(qx, qy), dtype=float), [0.5], colors="k",
               linewidths=1.0, linestyles="--")


def plot_active_study(rows, path=None, phantoms=None):
    """The study's figure; saves to ``path`` when given. Returns the figure.

    Row 1: per phantom, the active planner's palpations (physical run if any, else the
    first function run) in order, its estimated boundary (``is_stiff`` on a fine grid,
    red) and the true one (dashed). Rows 2 and 3: misclassified grid nodes (% of the grid)
    against palpations (% of the grid) and against simulated time (palpations and moves,
    s), per planner: thin lines the function runs, a thick line the physical run, a dot
    where each run ended.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    phantoms = dict(STUDY_PHANTOMS if phantoms is None else phantoms)
    names = list(dict.fromkeys(r.phantom for r in rows))
    fig, axes = plt.subplots(3, len(names), figsize=(5.0 * len(names), 13.5), squeeze=False,
                             gridspec_kw={"height_ratios": [1.15, 1, 1]})
    planners = [p for p in PLANNERS if any(r.planner == p for r in rows)]
    for col, name in enumerate(names):
        sel = [r for r in rows if r.phantom == name]
        ax = axes[0, col]
        act = [r for r in sel if r.planner == "active" and r.result is not None]
        shown = ([r for r in act if r.mode == "physical"] or act)[:1]
        if shown:
            row = shown[0]
            res = row.result
            x0, x1, y0, y1 = res.area
            gx = np.linspace(x0, x1, 241)
            gy = np.linspace(y0, y1, 241)
            qx, qy = np.meshgrid(gx, gy)
            est = res.is_stiff(qx, qy)
            ax.imshow(est, origin="lower", extent=np.array(res.area) / MM, cmap="Reds", alpha=0.25, vmin=0, vmax=1.5)
            ax.contour(gx / MM, gy / MM, est.astype(float), [0.5], colors="tab:red", linewidths=1.4)
            if name in phantoms:
                _boundary(ax, phantoms[name](tensor=False), res.area)
            pos = res.positions / MM
            ax.plot(pos[:, 0], pos[:, 1], "-", color="0.55", lw=0.6, zorder=1)
            for lev, colour, label in ((0, "tab:blue", "design"), (1, "tab:red", "active picks")):
                m = res.levels == lev
                ax.scatter(pos[m, 0], pos[m, 1], s=16, color=colour, zorder=2, label=f"{label} ({int(m.sum())})")
            qx1, qy1 = _grid_nodes(res)
            truth = np.asarray(phantoms[name](tensor=False).is_hard(qx1, qy1)) if name in phantoms else None
            if truth is not None:
                wrong = res.is_stiff(qx1, qy1) != truth
                if wrong.any():
                    ax.scatter(qx1[wrong] / MM, qy1[wrong] / MM, marker="x", color="k", s=30, zorder=3,
                               label=f"misclassified ({int(wrong.sum())})")
            ax.set_xlim(x0 / MM - 0.5, x1 / MM + 0.5)
            ax.set_ylim(y0 / MM - 0.5, y1 / MM + 0.5)
            ax.set_aspect("equal")
            ax.set_xlabel("x [mm]")
            ax.set_ylabel("y [mm]")
            ax.legend(fontsize=7, loc="upper right", framealpha=0.8)
            ax.set_title(f"{name}: active planner, {row.mode}\n{row.n_palpated} of {row.n_grid} nodes "
                         f"({100 * row.ratio_palpated:.0f} %), {row.misclassified} misclassified; "
                         "red: estimated, dashed: true", fontsize=9)
        for r_i, key in ((1, "n"), (2, "time")):
            ax = axes[r_i, col]
            for planner in planners:
                colour = _COLOURS[planner]
                for r in (r for r in sel if r.planner == planner):
                    if not len(r.history_n):
                        continue
                    xs = 100 * r.history_n / r.n_grid if key == "n" else r.history_time
                    ys = 100 * r.history_misclassified / r.n_grid
                    phys = r.mode == "physical"
                    ax.plot(xs, ys, "-", color=colour, lw=2.2 if phys else 0.7, alpha=1.0 if phys else 0.45,
                            zorder=3 if phys else 2)
                    ax.plot(xs[-1], ys[-1], "o", color=colour, ms=6 if phys else 3.5, mec="k" if phys else colour,
                            zorder=4)
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylim(0, 100)
            ax.axhline(1.0, color="0.6", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
            ax.set_ylabel("misclassified grid nodes [% of grid]")
            if key == "n":
                ax.set_xlim(0, 101)
                ax.set_xlabel("palpations [% of the grid's nodes]")
                ax.axvline(15.0, color="0.6", lw=0.8, ls=":")
            else:
                ax.set_xlabel("simulated time: palpations + moves [s]")
            ax.set_title(f"{name}", fontsize=9)
    handles = [Line2D([], [], color=_COLOURS[p], lw=2, label=_LABELS[p]) for p in planners]
    handles += [Line2D([], [], color="k", lw=2.2, label="thick: physical (palpated) run"),
                Line2D([], [], color="k", lw=0.7, alpha=0.5, label="thin: function field, one per noise and seed")]
    wide = len(names) >= 3
    fig.legend(handles=handles, loc="lower center", ncol=len(handles) if wide else 2, fontsize=8, frameon=False)
    speeds = [r.travel_m / r.move_s for r in rows if r.move_s > 0]
    moves = f"; moves at {speeds[0] / MM:.3g} mm/s" if speeds else ""
    fig.suptitle(f"Active palpation against the kernel search and the full raster{' ' if wide else chr(10)}"
                 f"(grid {rows[0].n_grid} nodes{moves})", fontsize=11)
    fig.tight_layout(rect=(0, 0.03 if wide else 0.06, 1, 0.97 if wide else 0.95))
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
