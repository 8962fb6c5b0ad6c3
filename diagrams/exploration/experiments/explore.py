"""The whole system on an unknown organ (shape, stiffness on the estimated surface, features), and
``palpate explore``: the study of one :func:`~palpate.diagrams.exploration.explore` run on an
:func:`~palpate.diagrams.exploration.pipeline.explore_phantom`, scored, with the ground-truth placement
beside it; its figure and its report."""

from __future__ import annotations

import math

import numpy as np

from ..kernel import kernel_search
from ..pipeline import ExplorationResult, ExplorationScore, explore, explore_phantom, score_exploration, sensed_eps
from ..pipeline.rules import MM, STAGES, _area
from ..pipeline.scoring import _truth_mask
from ..summary import EXPLORE_PALPATIONS
from .base import Context, Experiment, ExperimentResult, Single, _n

__all__ = ["explore_study", "explore_report", "plot_exploration", "EXPERIMENT", "SINGLE_RUNS"]


def _nearest_misclassified(positions, values, lattice, hard) -> float:
    """Fraction of ``lattice`` points (k, 2) whose nearest node's label (the segmentation rule) differs from
    ``hard``."""
    from scipy.spatial import cKDTree

    ok = np.isfinite(values) & (values > 0)
    _, found, c = sensed_eps(values[ok])
    est = np.zeros(len(lattice), dtype=bool)
    if found:
        est = values[ok][cKDTree(positions[ok]).query(lattice)[1]] > c["t"]
    return float(np.mean(est != hard))


def plot_exploration(result: ExplorationResult, score: ExplorationScore | None = None, truth=None, path=None,
                     title: str | None = None):
    """The surface, the stiffness map with its segmentation, and the followed paths; saved to ``path`` if given.

    ``truth`` (optional, drawn only): a phantom with ``boundary_y`` or clefts, for the dashed true features.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x0, x1, y0, y1 = result.area
    s = result.surface
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(13, 5.8), layout="constrained")
    ext = np.array([s.x[0], s.x[-1], s.y[0], s.y[-1]]) / MM
    im = ax_a.imshow(s.Z / MM, origin="lower", extent=ext, cmap="viridis", aspect="equal")
    fig.colorbar(im, ax=ax_a, label="estimated height z [mm]", shrink=0.85)
    ax_a.contour(s.x / MM, s.y / MM, s.Z / MM, levels=12, colors="white", linewidths=0.4, alpha=0.6)
    ax_a.set_title(f"(a) estimated surface ({result.scan['pattern']} scan at {result.rules['force']:.3g} N, "
                   f"{result.scan['points']} points)\nmax height uncertainty "
                   f"{result.rules['height_std_max'] / MM:.2f} mm" +
                   ("" if score is None else f"; max error {score.surface_max_error / MM:.3g} mm"), fontsize=10)
    ks = result.stiffness
    ok = np.isfinite(ks.criterion)
    qx, qy = np.meshgrid(np.linspace(x0, x1, 241), np.linspace(y0, y1, 241))
    stiff = result.is_stiff(qx, qy)
    ax_b.imshow(np.where(stiff, 0.15, 0.45), origin="lower", extent=np.array(result.area) / MM, cmap="Greys",
                vmin=0, vmax=1, aspect="equal")
    sc = ax_b.scatter(ks.positions[ok, 0] / MM, ks.positions[ok, 1] / MM, c=np.log10(ks.criterion[ok]), s=18,
                      cmap="plasma", edgecolor="k", linewidths=0.3, zorder=3)
    fig.colorbar(sc, ax=ax_b, label="log10 V [(N/m)^3] (Eq. 18)", shrink=0.85)
    colours = {"boundary": "tab:red", "groove": "tab:cyan"}
    for f in result.features:
        if f.path.shape[0]:
            for ax in (ax_a, ax_b):
                ax.plot(f.path[:, 0] / MM, f.path[:, 1] / MM, "o-", color=colours.get(f.kind, "k"), ms=3, lw=1.4,
                        zorder=4, label=f"followed {f.kind} ({f.reason})" if ax is ax_b else None)
                ax.plot(f.start[0] / MM, f.start[1] / MM, "*", color=colours.get(f.kind, "k"), ms=12, mec="k",
                        zorder=5)
    if truth is not None:
        if hasattr(truth, "boundary_y"):
            bx = np.linspace(x0, x1, 400)
            ax_b.plot(bx / MM, truth.boundary_y(bx) / MM, "k--", lw=1.0, label="true boundary")
        elif hasattr(truth, "stiffness"):
            tx, ty = np.meshgrid(np.linspace(x0, x1, 101), np.linspace(y0, y1, 101))
            mask = _truth_mask(truth, np.column_stack([tx.ravel(), ty.ravel()])).reshape(tx.shape)
            if mask.any() and not mask.all():
                ax_b.contour(tx / MM, ty / MM, mask.astype(float), levels=[0.5], colors="k", linestyles="--",
                             linewidths=1.0)
                ax_b.plot([], [], "k--", lw=1.0, label="true boundary")
        for c in list(getattr(truth, "clefts", ()) or ()) + ([truth.cleft] if getattr(truth, "cleft", None) else []):
            pts = np.asarray(c.points)
            for ax in (ax_a, ax_b):
                ax.plot(pts[:, 0] / MM, pts[:, 1] / MM, "k--", lw=1.0, label="true cleft" if ax is ax_b else None)
    for ax in (ax_a, ax_b):
        ax.set_xlim(x0 / MM, x1 / MM)
        ax.set_ylim(y0 / MM, y1 / MM)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    mis = "" if score is None else f"\nmisclassified {100 * score.misclassified_rate:.1f} % of the grid"
    ax_b.set_title(f"(b) stiffness map: {ks.n_nodes} nodes palpated on the estimate (light: stiffer){mis}, "
                   f"eps {result.rules['eps'] / 1e9:.3g} N^3/mm^3 (sensed), "
                   f"steps {result.rules['step_max'] / MM:.3g} -> "
                   f"{result.rules['step_min'] / MM:.3g} mm", fontsize=10)
    handles, _ = ax_b.get_legend_handles_labels()
    if handles:
        ax_b.legend(fontsize=8, loc="upper right")
    fig.suptitle(title or f"explore: {result.n_palpations} palpations, {result.simulated_time:.0f} s simulated, "
                          f"path {result.path_length:.2f} m. {result.features_note}", fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig




def explore_study(phantom: str = "two-material", seed: int = 0, area=None, quick: bool = False,
                  pattern: str = "cycloid", references: bool = True, keep: bool = False) -> dict:
    """One :func:`explore` of an :func:`explore_phantom`, scored, with the ground-truth placement beside it.

    ``quick``: scan lines 3 mm apart instead of 2 mm. ``references``: also run the
    kernel search with every node placed on the true surface along the true normal
    (the placement used before explore): with explore's sensed eps and steps, and, on
    the two-material phantom, exactly as the kernel_search experiment does (4 -> 1 mm,
    eps half the true contrast of V, ``run_stiffness_map``, nearest-node segmentation).
    Returns plain numbers (mm, s, m, fractions); ``keep`` adds the result and score
    objects (``"result"``, ``"score"``) for the figure.
    """
    from ..palpation import Palpator

    ph = explore_phantom(phantom)
    area = ph.area if area is None else _area(area)
    r = explore(ph.tissue, area, normal=ph.normal, pattern=pattern, spacing=(3.0 if quick else 2.0) * MM,
                seed=int(seed))
    score = score_exploration(r, ph.truth)
    out = {"phantom": phantom, "seed": int(seed), "area_mm": [1e3 * v for v in area], "quick": bool(quick),
           **score.as_dict_mm(),
           "force_n": r.rules["force"], "eps_n3_per_mm3": r.rules["eps"] / 1e9,
           "step_min_mm": 1e3 * r.rules["step_min"], "step_max_mm": 1e3 * r.rules["step_max"],
           "search_nodes": r.stiffness.n_nodes, "ratio_searched": r.stiffness.ratio_searched,
           "stiffness_feature": r.stiffness_feature, "features_note": r.features_note,
           "features": [{"kind": f.kind, "nodes": int(f.path.shape[0]), "length_mm": 1e3 * f.length,
                         "reason": f.reason} for f in r.features],
           "palpations_by_stage": {s: sum(1 for p in r.palpations if p.stage == s) for s in STAGES},
           "stages": r.stages, "wall_s": r.wall_time, "scan_points": r.scan["points"]}
    if references:
        ks = r.stiffness
        lx, ly = ks.full_grid()
        lattice = np.column_stack([a.ravel() for a in np.meshgrid(lx, ly)])
        hard = _truth_mask(ph.truth, lattice)
        ref = kernel_search(ph.tissue, r.rules["search_area"], r.rules["step_min"], r.rules["step_max"],
                            r.rules["eps"], palpate=Palpator(ph.tissue, seed=int(seed)))
        rate = _nearest_misclassified(ref.positions, ref.criterion, lattice, hard)
        out["truth_sensed"] = {"misclassified_rate": rate,
                               "nodes": ref.n_nodes, "simulated_s": ref.simulated_time,
                               "estimated_misclassified_rate": score.misclassified_rate}
        if hasattr(ph.truth, "is_hard"):
            from ..stiffness_map import phantom_tissue, run_stiffness_map, volume_contrast

            v_hard, v_soft = volume_contrast(ph.truth)
            eps_v = 0.5 * (v_hard - v_soft)
            run = run_stiffness_map(ph.truth, 1 * MM, 4 * MM, eps_v, "physical", "V",
                                    palpator=Palpator(phantom_tissue(ph.truth), seed=int(seed)), methods=("nearest",))
            out["truth_experiment"] = {"misclassified_rate": run.segmentations["nearest"].grid_misclassification,
                                       "nodes": run.n_nodes, "simulated_s": run.result.simulated_time,
                                       "eps_n3_per_mm3": eps_v / 1e9}
    if keep:
        out["result"], out["score"] = r, score
    return out


def _fmt(v, spec=".2f", scale=1.0, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(scale * v, spec) + unit


def explore_report(rows: list, kernel_search_rate: float | None = None) -> str:
    """The report's markdown on explore runs (from :func:`explore_study`'s rows): the table and the comparison."""
    lines = ["| organ | seed | surface max error (raw fit) | misclassified | ground-truth placement, same eps | "
             "feature path error | palpations | simulated | robot path |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ts = r.get("truth_sensed", {})
        lines.append(
            f"| {r['phantom']} | {r['seed']} | {_fmt(r['surface_max_error_mm'], '.3f')} mm "
            f"({_fmt(r['surface_max_error_uncorrected_mm'], '.2f')} mm) | "
            f"{_fmt(r['misclassified_rate'], '.1f', 100, ' %')} | "
            f"{_fmt(ts.get('misclassified_rate'), '.1f', 100, ' %')} | {_fmt(r['feature_path_error_mm'], '.2f')} mm | "
            f"{r['palpations']} | {r['simulated_s']:.0f} s | {r['path_length_m']:.2f} m |")
    text = "\n".join(lines) + "\n"
    refs = [r for r in rows if "truth_sensed" in r]
    if refs:
        text += ("\nThe stiffness search alone, on the estimated surface against the ground-truth placement "
                 "(every node at the true height along the true normal):\n\n"
                 "| organ | seed | placement | eps [N^3/mm^3] | steps [mm] | search nodes | misclassified | "
                 "search simulated |\n|---|---:|---|---:|---:|---:|---:|---:|\n")
        for r in refs:
            steps = f"{r['step_max_mm']:.3g} -> {r['step_min_mm']:.3g}"
            search_s = sum(r["stages"].get(k, {}).get("simulated_s", 0.0) for k in ("coarse", "kernel"))
            text += (f"| {r['phantom']} | {r['seed']} | estimated surface (explore) | "
                     f"{r['eps_n3_per_mm3']:.4g} (sensed) | {steps} (sensed) | {r['search_nodes']} | "
                     f"{100 * r['misclassified_rate']:.1f} % | "
                     f"{search_s:.0f} s |\n")
            ts = r["truth_sensed"]
            text += (f"| {r['phantom']} | {r['seed']} | true surface, explore's eps and steps | "
                     f"{r['eps_n3_per_mm3']:.4g} | {steps} | {ts['nodes']} | {100 * ts['misclassified_rate']:.1f} % | "
                     f"{ts['simulated_s']:.0f} s |\n")
            te = r.get("truth_experiment")
            if te:
                text += (f"| {r['phantom']} | {r['seed']} | true surface, as the kernel_search experiment | "
                         f"{te['eps_n3_per_mm3']:.4g} (half the true contrast) | 4 -> 1 | {te['nodes']} | "
                         f"{100 * te['misclassified_rate']:.1f} % | {te['simulated_s']:.0f} s |\n")
    two = [r for r in rows if r["phantom"] == "two-material"]
    if two:
        est = float(np.mean([r["misclassified_rate"] for r in two]))
        exp = [r["truth_experiment"]["misclassified_rate"] for r in two if "truth_experiment" in r]
        same = [r["truth_sensed"]["misclassified_rate"] for r in two if "truth_sensed" in r]
        text += (f"\nOn the two-material phantom, placing every palpation on the *estimated* surface along the "
                 f"*estimated* normal misclassifies {100 * est:.1f} % of the 1 mm grid (mean over "
                 f"{len(two)} seed{'s' if len(two) != 1 else ''}; the issue's bound: 2 %)")
        if exp:
            text += (f"; the ground-truth placement used so far (the kernel_search experiment's search, "
                     f"4 -> 1 mm, eps half the true contrast) misclassifies {100 * float(np.mean(exp)):.1f} %")
        if same:
            text += (f", and the ground-truth placement with explore's own sensed eps and steps "
                     f"{100 * float(np.mean(same)):.1f} %")
        if kernel_search_rate is not None:
            text += f" (the kernel_search experiment of this run: {100 * kernel_search_rate:.1f} %)"
        text += ".\n\n"
    text += ("Every threshold and step came from what was sensed: the force from the touch-down's stiffness, "
             "eps from the contrast of the first coarse grid, the steps from the probe's contact radius at the "
             "touch-down's indentation (the rules are in the docstring of palpate.diagrams.exploration.pipeline). The surface error is "
             "of the estimate with the scan force's deflection added back (in brackets: the raw fit, which lies "
             "F/k below the organ); the feature path error is the largest distance of a followed node to the "
             "true boundary.")
    return text


def _run_explore(ctx: Context) -> ExperimentResult:
    seeds = ctx.seeds(1 if ctx.quick else 3)
    organs = ("two-material",) if ctx.quick else ("two-material", "kidney-inclusion")
    grid = [{"phantom": name, "quick": ctx.quick, "keep": True} for name in organs]
    rows = ctx.sweep(explore_study, grid, seeds).values
    for name in organs:
        first = next(r for r in rows if r["phantom"] == name)
        truth = explore_phantom(name).truth
        fig = plot_exploration(first["result"], first["score"], truth,
                   title=f"explore() on the {name} phantom, seed {first['seed']}: the estimated surface, the stiffness "
                         f"map palpated on it, the followed boundary (dashed: the truth)")
        ctx.figure(fig, f"explore_{name.replace('-', '_')}.png")
    light = [{k: v for k, v in r.items() if k not in ("result", "score")} for r in rows]
    head = [r for r in light if r["phantom"] == "two-material"]

    def mean(key):
        vals = [r[key] for r in head if r.get(key) is not None and math.isfinite(r[key])]
        return float(np.mean(vals)) if vals else None

    values = {"explore.surface_max_error_mm": mean("surface_max_error_mm"),
              "explore.misclassified_rate": mean("misclassified_rate"),
              "explore.feature_path_error_mm": mean("feature_path_error_mm"),
              EXPLORE_PALPATIONS: mean("palpations"), "explore.simulated_s": mean("simulated_s"),
              "explore.path_length_m": mean("path_length_m")}
    truth_rates = [r["truth_experiment"]["misclassified_rate"] for r in head if "truth_experiment" in r]
    notes = {"explore.misclassified_rate": (
        "Palpations on the estimated surface; the ground-truth placement of the kernel_search experiment gives "
        f"{100 * float(np.mean(truth_rates)):.1f} % (mean over {_n(len(truth_rates), 'seed')}, same phantom)."
        if truth_rates else "")}
    text = ("`explore(tissue, area)` on organs it was not described to: a touch-down, a cycloid shape scan, the "
            "kernel search with every node on the estimated surface along the estimated normal, and the "
            "stiffness boundary it found followed by a predictor-corrector (Algorithm 2 with the stiffness "
            "contrast in place of the force). "
            + ("`--quick` scans with 3 mm between lines (2 mm in the full run) and explores the two-material "
               "phantom only. " if ctx.quick else "")
            + f"{_n(len(seeds), 'seed')} per organ.\n\n" + explore_report(light))
    return ExperimentResult(values=values, details={"seeds": seeds, "runs": light}, notes=notes, text=text)


def _single_explore(params: dict, ctx: Context) -> ExperimentResult:
    area = None if params["area_mm"] is None else tuple(1e-3 * v for v in params["area_mm"])
    run = explore_study(params["phantom"], params["seed"], area=area, quick=params["quick"], pattern=params["pattern"],
                references=False, keep=True)
    r, score = run.pop("result"), run.pop("score")
    ctx.figure(plot_exploration(r, score, explore_phantom(params["phantom"]).truth), "explore.png")
    values = {k: v for k, v in run.items() if k not in ("stages", "feature_errors")}
    text = (f"explore() on the {params['phantom']} phantom (seed {params['seed']}): {r.summary()}\n"
            f"  {r.features_note}\n"
            f"  against the truth: surface max error {run['surface_max_error_mm']:.3f} mm, misclassified "
            f"{100 * run['misclassified_rate']:.1f} % of {run['grid_nodes']} grid nodes, feature path error "
            + ("—" if run["feature_path_error_mm"] is None else f"{run['feature_path_error_mm']:.3f} mm"))
    return ExperimentResult(values=values, details={"stages": run["stages"], "feature_errors": run["feature_errors"]},
                            text=text)


EXPERIMENT = Experiment("explore", "The whole system on an unknown organ: shape, stiffness on the estimated surface, "
                        "features", _run_explore, 20.0, 90.0)
SINGLE_RUNS = {"explore": Single("explore", _single_explore)}
