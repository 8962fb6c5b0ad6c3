"""Shape scanning: raster against cycloid on the kidney lobe (Figs. 9, 10), and ``palpate scan``."""

from __future__ import annotations

import math

from ..continuous_scan import default_fit, figure_cross_sections, kidney_comparison, like_for_like, saddle_comparison
from ..shape import direction_asymmetry, pattern_study, shape_scan

from .base import Context, Experiment, ExperimentResult, Single, _mean, _n

SHAPE_HEADLINE_FRICTION = 0.1
"""The friction coefficient of the headline shape numbers (instrument on tissue: 0.02-0.3)."""


def shape_point(pattern: str, friction: float, seed: int, force: float = 0.075, spacing_mm: float = 2.0,
                a_mm: float = 1.0 / math.pi, b_mm: float = 2.0, keep: bool = False) -> dict:
    """One shape scan of the kidney-lobe phantom over its 20 x 20 mm patch; errors in mm.

    ``keep`` adds what the figures need: the fitted grid, the truth, the cross-sections
    and a thinned point cloud.
    """
    import numpy as np

    from palpate.plants.phantoms import kidney_lobe
    lobe = kidney_lobe()
    r = shape_scan(lobe.surface, lobe.bounds, pattern, normal=lobe.a_priori_normal, force=force,
                   spacing=spacing_mm * 1e-3, a=a_mm * 1e-3, b=b_mm * 1e-3, friction=friction, seed=seed,
                   stiffness=lobe.stiffness, truth=lobe.true_height, compensate=False)
    out = {
        "pattern": pattern, "friction": friction, "seed": seed,
        "max_error_mm": 1e3 * r.errors["max"], "rms_error_mm": 1e3 * r.errors["rms"],
        "mean_error_mm": 1e3 * r.errors["mean"], "asymmetry_mm": 1e3 * direction_asymmetry(r),
        "points": len(r.points), "contact_points": len(r.contact), "retractions": int(r.retractions),
        "simulated_s": float(r.simulated_time), "wall_s": float(r.wall_time),
    }
    if keep:
        x, y, Z = r.grid
        step = max(1, len(r.points) // 4000)
        out.update(grid_x_mm=1e3 * x, grid_y_mm=1e3 * y, fit_mm=1e3 * Z, truth_mm=1e3 * r.truth,
                   points_mm=1e3 * r.points[::step],
                   sections={f"{1e3 * dy:+g}": [1e3 * np.asarray(a) for a in v]
                             for dy, v in r.errors["cross_sections"].items()},
                   centre_y_mm=1e3 * 0.5 * (lobe.bounds[2] + lobe.bounds[3]),
                   a_priori_error_mean_deg=lobe.a_priori_error_mean_deg,
                   a_priori_error_max_deg=lobe.a_priori_error_max_deg)
    return out


def nice_ticks(lo: float, hi: float, nbins: int = 8):
    """Round tick values (steps of 1, 2 or 5 times a power of ten) covering ``lo`` to ``hi``."""
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(nbins=nbins, steps=[1, 2, 5, 10]).tick_values(float(lo), float(hi))


def _round_colorbar(cbar, lo: float, hi: float, nbins: int = 7) -> None:
    """Put the colour bar's ticks on round values within [lo, hi]."""

    ticks = nice_ticks(lo, hi, nbins)
    span = hi - lo
    cbar.set_ticks(ticks[(ticks >= lo - 1e-9 * span) & (ticks <= hi + 1e-9 * span)])


def shape_figure(raster: dict, cycloid: dict, subtitle: str):
    """Fig. 9: (a) cycloid and (b) raster fitted surfaces on one colour scale and one extent, (c) cross-sections."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig = plt.figure(figsize=(12, 9.5), layout="constrained")
    gs = fig.add_gridspec(2, 2, height_ratios=[1.25, 1])
    ax_a = fig.add_subplot(gs[0, 0])
    ax_b = fig.add_subplot(gs[0, 1], sharex=ax_a, sharey=ax_a)
    both = np.concatenate([np.ravel(cycloid["fit_mm"]), np.ravel(raster["fit_mm"])])
    lo, hi = float(np.nanmin(both)), float(np.nanmax(both))
    levels = nice_ticks(lo, hi, 20)
    # one extent for both panels: the union of the two fitted grids
    x0 = min(np.min(r["grid_x_mm"]) for r in (cycloid, raster))
    x1 = max(np.max(r["grid_x_mm"]) for r in (cycloid, raster))
    y0 = min(np.min(r["grid_y_mm"]) for r in (cycloid, raster))
    y1 = max(np.max(r["grid_y_mm"]) for r in (cycloid, raster))
    cs = None
    for ax, r, letter in ((ax_a, cycloid, "a"), (ax_b, raster, "b")):
        cs = ax.contourf(r["grid_x_mm"], r["grid_y_mm"], r["fit_mm"], levels=levels, cmap="viridis")
        pts = np.asarray(r["points_mm"])
        ax.plot(pts[:, 0], pts[:, 1], ",", color="white", alpha=0.5)
        for key in r["sections"]:
            ax.axhline(r["centre_y_mm"] + float(key), color="red", lw=0.8, ls="--")
        ax.set_title(f"({letter}) {r['pattern']} scan: fitted surface and probe points, max error "
                     f"{r['max_error_mm']:.2f} mm", fontsize=10)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_label(f"({letter})")
    ax_a.set_xlim(x0, x1)
    ax_a.set_ylim(y0, y1)
    for ax in (ax_a, ax_b):
        ax.set_aspect("equal", adjustable="box")
    cbar = fig.colorbar(cs, ax=[ax_a, ax_b], label="fitted height z [mm]", shrink=0.95)
    cbar.ax.set_label("colorbar")
    _round_colorbar(cbar, levels[0], levels[-1])
    keys = list(cycloid["sections"])
    ax = fig.add_subplot(gs[1, :])
    for j, key in enumerate(keys):
        x, zc, zt = cycloid["sections"][key]
        _, zr, _ = raster["sections"][key]
        color = f"C{j}"
        ax.plot(x, zc, "-", color=color, label=f"y = {cycloid['centre_y_mm'] + float(key):+.0f} mm: cycloid")
        ax.plot(x, zr, "--", color=color, label="raster")
        ax.plot(x[::4], np.asarray(zt)[::4], "D", color=color, ms=4, mfc="none", label="ground truth")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_xlim(x0, x1)
    ax.set_title("(c) cross-sections at the red lines of (a), (b): cycloid (solid), raster (dashed), "
                 "ground truth (diamonds)", fontsize=10)
    ax.set_label("(c)")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    fig.suptitle(f"Fig. 9: shape estimates of the kidney lobe under hybrid force-motion control ({subtitle})")
    return fig


def _shape_figures(ctx: Context, raster: dict, cycloid: dict, subtitle: str) -> None:
    """Fig. 9 (surfaces and cross-sections, raster against cycloid) and Fig. 10 (the cycloid's error)."""
    ctx.figure(shape_figure(raster, cycloid, subtitle), "fig09_shape_raster_vs_cycloid.png")
    _shape_error_figure(ctx, cycloid, subtitle, "fig10_shape_error_cycloid.png")


def shape_error_figure(run: dict, subtitle: str):
    """Fig. 10: fitted - true height of one scan, (a) signed and (b) with its mean removed.

    The probe indents the tissue under the setpoint force, so the signed error
    is dominated by a nearly uniform bias; panel (b) subtracts the map's mean
    so that the structure the scan pattern leaves is visible.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    err = np.asarray(run["fit_mm"], dtype=float) - np.asarray(run["truth_mm"], dtype=float)
    mean = float(np.nanmean(err))
    centred = err - mean
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(12, 5.4), sharex=True, sharey=True, layout="constrained")
    panels = ((ax_a, err, "(a) signed error: fitted - true height",
               "fitted - true height [mm]", "signed"),
              (ax_b, centred, f"(b) the same with its mean ({mean:+.2f} mm) removed\nstd "
                              f"{float(np.nanstd(err)):.2f} mm, range {float(np.nanmin(centred)):+.2f} to "
                              f"{float(np.nanmax(centred)):+.2f} mm",
               "fitted - true height - mean [mm]", "mean removed"))
    for ax, data, title, label, tag in panels:
        lim = float(np.nanmax(np.abs(data)))
        lim = lim if lim > 0 else 1.0
        cs = ax.pcolormesh(run["grid_x_mm"], run["grid_y_mm"], data, cmap="RdBu_r", vmin=-lim, vmax=lim,
                           shading="auto")
        cbar = fig.colorbar(cs, ax=ax, label=label, shrink=0.9)
        cbar.ax.set_label(f"colorbar {tag}")
        _round_colorbar(cbar, -lim, lim)
        ax.set_xlabel("x [mm]")
        if ax is ax_a:
            ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(title, fontsize=10)
        ax.set_label(tag)
    fig.suptitle(f"Fig. 10: error of the {run['pattern']} scan's surface estimate: max {run['max_error_mm']:.2f} mm, "
                 f"RMS {run['rms_error_mm']:.2f} mm ({subtitle})", fontsize=11)
    return fig


def _shape_error_figure(ctx: Context, run: dict, subtitle: str, name: str) -> None:
    """Fig. 10 into ``name``."""
    ctx.figure(shape_error_figure(run, subtitle), name)


def shape_study_point(friction: float, seed: int) -> list:
    """The module's raster-against-cycloid pattern_study (``pattern_study``) at one friction and seed; errors in mm."""
    from palpate.plants.phantoms import kidney_lobe
    lobe = kidney_lobe()
    rows = pattern_study(lobe.surface, lobe.bounds, frictions=(friction,), seeds=(seed,), normal=lobe.a_priori_normal,
                 stiffness=lobe.stiffness, truth=lobe.true_height)
    out = []
    for r in rows:
        row = {k: v for k, v in r.items() if k not in ("max", "rms", "mean", "asymmetry")}
        row.update(max_error_mm=1e3 * r["max"], rms_error_mm=1e3 * r["rms"], mean_error_mm=1e3 * r["mean"],
                   asymmetry_mm=1e3 * r["asymmetry"])
        out.append(row)
    return out


def _filter_sentence(per_mu: list) -> str:
    """What the motion-space force filter, rather than the pattern, contributes (from the study's rows)."""
    pairs = [(p["cycloid_max_error_mm"], p["cycloid_unfiltered_max_error_mm"], p["raster_max_error_mm"],
              p["raster_filtered_max_error_mm"]) for p in per_mu]
    if any(v is None for row in pairs for v in row):
        return ""
    share = [(r - rf) / (r - c) for c, cu, r, rf in pairs if r - c > 0]
    unfiltered_gain = [100 * (r - cu) / r for c, cu, r, rf in pairs]
    if not share:
        return ""
    return (f"Without the force filter the cycloid's reduction is {min(unfiltered_gain):.0f} to "
            f"{max(unfiltered_gain):.0f} %; filtering the raster's points the same way removes "
            f"{100 * min(share):.0f} to {100 * max(share):.0f} % of its gap to the cycloid: in this simulation "
            "most of the cycloid's advantage comes from the filter rather than from the pattern itself (the "
            "paper filtered only the cycloid, pairing it with the unfiltered raster, as the headline numbers do).")


def shape_task(kind: str, seed: int, friction: float = SHAPE_HEADLINE_FRICTION, pattern: str = "cycloid"):
    """A sweep point of the shape experiment: the ``study`` rows at a friction, one ``figure`` scan, or the
    compensated-against-uncompensated comparison of the ``kidney`` lobe or the steeper ``saddle``."""
    if kind == "study":
        return shape_study_point(friction, seed)
    if kind == "kidney":
        return kidney_comparison(seed, friction)
    if kind == "saddle":
        return saddle_comparison(seed, friction)
    return shape_point(pattern, friction, seed, keep=True)


def _compensation_text(kidney: dict, saddle: dict) -> str:
    lines = ["Indentation taken out (beyond the paper, issue 15): the same scans with a 1 Hz excitation on the "
             "force set-point and a forgetting-factor RLS of the normal stiffness and damping running in the "
             "loop; every point moved out by its estimated indentation (`shape_scan(compensate=True)`, "
             "`palpate.diagrams.exploration.continuous_scan`). The steeper surface is a tilted saddle with a bump "
             f"(slopes up to {saddle['max_slope_deg']:.0f} deg, a-priori normal off by "
             f"{saddle['a_priori_error_mean_deg']:.0f} deg on average, {saddle['a_priori_error_max_deg']:.0f} "
             "deg at most). Max error, mm:", "",
             "| surface | pattern | uncompensated | compensated | compensated / uncompensated simulated time |",
             "|---|---|---:|---:|---:|"]
    for name, cmp_ in (("kidney lobe", kidney), ("saddle with bump", saddle)):
        for p in ("raster", "cycloid"):
            u, c = default_fit(cmp_["rows"], p, False), default_fit(cmp_["rows"], p, True)
            lines.append(f"| {name} | {p} | {u['max_error_mm']:.2f} | {c['max_error_mm']:.2f} | "
                         f"{cmp_['time_ratio'][p]:.3f} |")
    lines += ["", "Raster against cycloid, treated alike first (kidney lobe, friction "
              f"{kidney['friction']:g}, seed {kidney['seed']}):", "",
              "| comparison | compensated | raster max [mm] | cycloid max [mm] | cycloid's reduction |",
              "|---|---|---:|---:|---:|"]
    for x in like_for_like(kidney["rows"]):
        lines.append(f"| {x['comparison']} | {'yes' if x['compensated'] else 'no'} | {x['raster_max_error_mm']:.2f} | "
                     f"{x['cycloid_max_error_mm']:.2f} | {x['reduction_pct']:.1f} % |")
    return "\n".join(lines)


def _shape_sweep_figure(ctx: Context, rows: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    mus = sorted({r["friction"] for r in rows})
    for pattern, filtered, style in (("raster", False, "s--"), ("cycloid", True, "o-"),
                                     ("raster", True, "s:"), ("cycloid", False, "o:")):
        sel = [r for r in rows if r["pattern"] == pattern and r["filtered"] == filtered]
        mean = [_mean([r for r in sel if r["friction"] == m], "max_error_mm") for m in mus]
        spread = [float(np.std([r["max_error_mm"] for r in sel if r["friction"] == m])) for m in mus]
        paper = filtered == (pattern == "cycloid")
        ax1.errorbar(mus, mean, yerr=spread, fmt=style, capsize=3, alpha=1.0 if paper else 0.5,
                     label=f"{pattern}, {'filtered' if filtered else 'unfiltered'}" + (" (paper)" if paper else ""))
        if not filtered:
            ax2.plot(mus, [_mean([r for r in sel if r["friction"] == m], "asymmetry_mm") for m in mus], style,
                     label=pattern)
    for ax in (ax1, ax2):
        ax.set_xticks(mus)
    ax1.set_xlabel("friction coefficient")
    ax1.set_ylabel("max surface error [mm]")
    ax1.set_title("Max error against friction (mean and spread over seeds)", fontsize=10)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.axhline(0, color="k", lw=0.8)
    ax2.set_xlabel("friction coefficient")
    ax2.set_ylabel("downhill - uphill residual [mm]")
    ax2.set_title("Direction direction_asymmetry at matched slope (Fig. 2)", fontsize=10)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle("Supplement to Fig. 9: shape scanning of the kidney lobe over friction, where the cycloid helps "
                 "(Sec. 5.1)")
    fig.tight_layout()
    ctx.figure(fig, "fig09b_shape_friction_sweep.png")


def _run_shape(ctx: Context) -> ExperimentResult:
    frictions = (0.1, 0.3) if ctx.quick else (0.02, 0.05, 0.1, 0.2, 0.3)
    seeds = ctx.seeds(1 if ctx.quick else 3)
    # the module's pattern_study at every (friction, seed), then the two scans the figures draw
    g = [{"kind": "study", "friction": m} for m in frictions]
    ctx.progress.total(len(g) * len(seeds) + 4)
    studies = ctx.sweep(shape_task, g, seeds, total=False).values
    scans = ctx.sweep(shape_task, [{"kind": "figure", "pattern": p} for p in ("raster", "cycloid")], seeds[:1],
                      total=False).values
    kidney, saddle = ctx.sweep(shape_task, [{"kind": "kidney"}, {"kind": "saddle"}], seeds[:1], total=False).values
    ctx.figure(figure_cross_sections({"kidney": kidney, "saddle": saddle}), "shape_compensated_sections.png")
    rows = [row for v in studies for row in v]
    figs = {v["pattern"]: v for v in scans}
    paper = [r for r in rows if r["paper"]]
    head = {p: [r for r in paper if r["pattern"] == p and r["friction"] == SHAPE_HEADLINE_FRICTION]
            for p in ("raster", "cycloid")}
    raster_max, cycloid_max = _mean(head["raster"], "max_error_mm"), _mean(head["cycloid"], "max_error_mm")
    reduction = 100.0 * (raster_max - cycloid_max) / raster_max
    _shape_figures(ctx, figs["raster"], figs["cycloid"], f"friction {SHAPE_HEADLINE_FRICTION:g}, seed {seeds[0]}")
    _shape_sweep_figure(ctx, rows)

    def at(m, pattern, filtered=None, key="max_error_mm"):
        sel = [x for x in rows if x["pattern"] == pattern and x["friction"] == m
               and (x["paper"] if filtered is None else x["filtered"] == filtered)]
        return _mean(sel, key)

    like_reduction = {}
    for f in (False, True):
        r, c = at(SHAPE_HEADLINE_FRICTION, "raster", f), at(SHAPE_HEADLINE_FRICTION, "cycloid", f)
        like_reduction[f] = 100.0 * (r - c) / r
    per_mu = []
    for m in frictions:
        r, c = at(m, "raster"), at(m, "cycloid")
        per_mu.append({"friction": m, "raster_max_error_mm": r, "cycloid_max_error_mm": c,
                       "cycloid_unfiltered_max_error_mm": at(m, "cycloid", False),
                       "raster_filtered_max_error_mm": at(m, "raster", True),
                       "cycloid_reduction_pct": 100.0 * (r - c) / r,
                       "raster_asymmetry_mm": at(m, "raster", key="asymmetry_mm"),
                       "cycloid_asymmetry_mm": at(m, "cycloid", key="asymmetry_mm")})
    helps = [p["friction"] for p in per_mu if p["cycloid_reduction_pct"] > 0]
    hurts = [p["friction"] for p in per_mu if p["cycloid_reduction_pct"] <= 0]
    mean_err = _mean(head["cycloid"], "mean_error_mm")
    lobe = figs["cycloid"]

    def fmt(v):
        return "—" if v is None else f"{v:.2f}"

    text = (
        f"Kidney-lobe phantom (20 x 20 mm patch of an ellipsoidal lobe, 40 N/m; the a-priori normal is "
        f"{lobe['a_priori_error_mean_deg']:.0f} deg off the true normals on average, "
        f"{lobe['a_priori_error_max_deg']:.0f} deg at most, as in the paper), force setpoint 0.075 N, line "
        f"spacing 2 mm, cycloid a = 1/pi mm, b = 2 mm, surfaces fitted by gridfit: the shape module's "
        f"`pattern_study` at frictions {', '.join(f'{m:g}' for m in frictions)}, {_n(len(seeds), 'seed')} each. As in "
        f"the paper the raster is fitted unfiltered and the cycloid after dropping the points whose motion-space "
        f"force error exceeds 0.02 N; the headline numbers are at friction {SHAPE_HEADLINE_FRICTION:g}, averaged "
        f"over seeds.\n\n"
        "| friction | raster max [mm] | cycloid max [mm] | cycloid's reduction | cycloid unfiltered [mm] | "
        "raster filtered [mm] | direction_asymmetry raster / cycloid [mm] |\n|---:|---:|---:|---:|---:|---:|---:|\n"
        + "".join(f"| {p['friction']:g} | {fmt(p['raster_max_error_mm'])} | {fmt(p['cycloid_max_error_mm'])} | "
                  f"{p['cycloid_reduction_pct']:.1f} % | {fmt(p['cycloid_unfiltered_max_error_mm'])} | "
                  f"{fmt(p['raster_filtered_max_error_mm'])} | "
                  f"{fmt(p['raster_asymmetry_mm'])} / {fmt(p['cycloid_asymmetry_mm'])} |\n" for p in per_mu)
        + f"\nThe cycloid lowers the maximum error at friction {', '.join(f'{m:g}' for m in helps) or 'none'}"
        + (f" and does not at {', '.join(f'{m:g}' for m in hurts)}" if hurts else "")
        + ". " + _filter_sentence(per_mu)
        + f" The cycloid's mean signed error is {mean_err:+.2f} mm: the probe indents the tissue under the "
        "setpoint force (F/k = 0.075 N / 40 N/m = 1.9 mm), a bias common to both patterns that no scan pattern "
        "removes. The direction_asymmetry column is the module's `direction_asymmetry`: the mean residual of the points "
        "sliding downhill minus that of the points sliding uphill at matched slope (the effect of Fig. 2); the "
        "friction-sweep figure plots it against friction."
    )
    text += ("\n\nTreated alike at friction " f"{SHAPE_HEADLINE_FRICTION:g} ({_n(len(seeds), 'seed')}), the cycloid "
             f"lowers the max error by {like_reduction[False]:.1f} % with neither pattern filtered and by "
             f"{like_reduction[True]:.1f} % with both filtered; the paper's pairing (filtered cycloid against "
             f"unfiltered raster) gives {reduction:.1f} %.\n\n" + _compensation_text(kidney, saddle))
    notes = {"shape.cycloid.max_error_mm": f"Simulated lobe, friction {SHAPE_HEADLINE_FRICTION:g}, "
                                           f"{_n(len(seeds), 'seed')}.",
             "shape.cycloid_reduction_pct": "The paper's pairing: the filtered cycloid against the unfiltered "
                                            "raster. Over friction: see the report's shape section.",
             "shape.like_for_like_reduction_pct": f"Neither filtered; both filtered: {like_reduction[True]:.1f} %.",
             "shape.compensated.max_error_mm": "Cycloid, indentation taken out by the in-loop stiffness estimate.",
             "shape.compensated.steep_max_error_mm": "Cycloid on a tilted saddle with a bump (slopes to "
                                                     f"{saddle['max_slope_deg']:.0f} deg)."}
    return ExperimentResult(
        values={"shape.raster.max_error_mm": raster_max,
                "shape.raster.rms_error_mm": _mean(head["raster"], "rms_error_mm"),
                "shape.cycloid.max_error_mm": cycloid_max,
                "shape.cycloid.rms_error_mm": _mean(head["cycloid"], "rms_error_mm"),
                "shape.cycloid_reduction_pct": reduction,
                "shape.like_for_like_reduction_pct": like_reduction[False],
                "shape.compensated.max_error_mm": default_fit(kidney["rows"], "cycloid", True)["max_error_mm"],
                "shape.compensated.steep_max_error_mm": default_fit(saddle["rows"], "cycloid", True)["max_error_mm"]},
        details={"headline_friction": SHAPE_HEADLINE_FRICTION, "seeds": seeds, "by_friction": per_mu, "runs": rows,
                 "like_for_like_filtered_reduction_pct": like_reduction[True],
                 "compensation": {name: {k: v for k, v in c.items() if k != "sections"}
                                  for name, c in (("kidney", kidney), ("saddle", saddle))}},
        notes=notes, text=text)


_SHAPE_ROW_KEYS = ("pattern", "friction", "seed", "max_error_mm", "rms_error_mm", "mean_error_mm",
                   "asymmetry_mm", "points", "contact_points", "retractions", "simulated_s", "wall_s")


def _single_scan(params: dict, ctx: Context) -> ExperimentResult:
    patterns = ("raster", "cycloid") if params["pattern"] == "both" else (params["pattern"],)
    kw = {k: params[k] for k in ("force", "spacing_mm", "a_mm", "b_mm")}
    g = [dict(kw, pattern=p, friction=params["friction"], keep=True) for p in patterns]
    rows = ctx.sweep(shape_point, g, [params["seed"]]).values
    by = {r["pattern"]: r for r in rows}
    subtitle = f"friction {params['friction']:g}, force {params['force']:g} N, seed {params['seed']}"
    if len(by) == 2:
        _shape_figures(ctx, by["raster"], by["cycloid"], subtitle)
    else:
        (p, r), = by.items()
        _shape_error_figure(ctx, r, subtitle, f"fig10_shape_error_{p}.png")
    values = {}
    lines = [f"shape scan of the kidney lobe ({subtitle}):"]
    for p, r in by.items():
        values[f"{p}.max_error_mm"] = r["max_error_mm"]
        values[f"{p}.rms_error_mm"] = r["rms_error_mm"]
        lines.append(f"  {p:<8} max error {r['max_error_mm']:.3f} mm, RMS {r['rms_error_mm']:.3f} mm, "
                     f"mean {r['mean_error_mm']:+.3f} mm, direction direction_asymmetry {r['asymmetry_mm']:+.3f} mm, "
                     f"{r['points']} points, {r['simulated_s']:.0f} s simulated")
    if len(by) == 2:
        values["cycloid_reduction_pct"] = 100 * (by["raster"]["max_error_mm"] - by["cycloid"]["max_error_mm"]) / \
            by["raster"]["max_error_mm"]
        lines.append(f"  the cycloid's reduction of the max error: {values['cycloid_reduction_pct']:.1f} %")
    return ExperimentResult(values=values, details={"runs": [{k: v for k, v in r.items() if k in _SHAPE_ROW_KEYS}
                                                             for r in rows]}, text="\n".join(lines))


EXPERIMENT = Experiment("shape", "Shape scanning: raster against cycloid (Figs. 9, 10)", _run_shape, 30.0, 75.0)
SINGLE_RUNS = {"scan": Single("scan", _single_scan)}
