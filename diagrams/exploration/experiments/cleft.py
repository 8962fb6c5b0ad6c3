"""Cleft following by the predictor-corrector of Algorithm 2 (Figs. 12, 13), and ``palpate follow-cleft``."""

from __future__ import annotations


from ..cleft import follow_cleft
from ..cleft import phantom_start
from ..cleft import phantom_tissue

from .base import Context, Experiment, ExperimentResult, Single, _fmt_mean, _mean, _n

CLEFT_START_DEPTH_MM = 1.5
"""How far below the surface the probe is inserted at the cleft's start, mm (as the cleft module's tests)."""

FISSURE_EPS_F = None
"""Corrector force threshold on the fissure, N (None: the follower's default). Inside the fissure's slot the
walls push horizontally and balance on its centre line, so the dome's slope puts no normal force into the plane
of motion and the default holds."""


def _cleft_setup(phantom: str, friction: float, amplitude_mm: float = 5.0, wavelength_mm: float = 40.0):
    """(phantom, Tissue, start (3,), heading (3,)) of the foam cleft (Fig. 12) or the kidney fissure (Fig. 13)."""
    from palpate.plants.phantoms import foam_cleft, kidney_fissure
    if phantom == "foam":
        ph = foam_cleft(amplitude=amplitude_mm * 1e-3, wavelength=wavelength_mm * 1e-3)
    else:
        ph = kidney_fissure()
    start, heading = phantom_start(ph, CLEFT_START_DEPTH_MM * 1e-3)
    return ph, phantom_tissue(ph, friction=friction), start, heading


def cleft_point(seed: int, phantom: str = "foam", amplitude_mm: float = 5.0, wavelength_mm: float = 40.0,
                friction: float = 0.1, distance_mm: float | None = None, mu_p_mm: float | None = None,
                mu_c_mm: float | None = None, eps_f: float | None = None, keep: bool = False,
                remedy: bool = True, max_duration_s: float | None = None) -> dict:
    """One run of Algorithm 2 along a phantom's cleft; errors in mm (distance of each node to the true curve).

    ``friction`` is the tissue's (its top surface, and cleft walls without their own: the foam's); the kidney
    fissure's walls have their own (wet, sticky at 8 <= x <= 10 mm). ``remedy=False`` switches the cycling
    remedy off; ``max_duration_s`` caps the simulated time (a stalled follower ends by "timeout").
    """
    import numpy as np
    ph, tissue, start, heading = _cleft_setup(phantom, friction, amplitude_mm, wavelength_mm)
    distance = (distance_mm * 1e-3 if distance_mm is not None else float(ph.cleft.length))
    if eps_f is None and phantom == "fissure":
        eps_f = FISSURE_EPS_F
    kw = {k: v for k, v in (("mu_p", None if mu_p_mm is None else mu_p_mm * 1e-3),
                            ("mu_c", None if mu_c_mm is None else mu_c_mm * 1e-3), ("eps_f", eps_f)) if v is not None}
    if max_duration_s is None:
        r = follow_cleft(tissue, start, heading, distance, seed=seed, remedy=bool(remedy), **kw)
    else:
        from palpate.diagrams.exploration.cleft import CleftFollower, CleftSettings

        follower = CleftFollower(tissue, CleftSettings(remedy=bool(remedy), **kw))
        r = follower.run(start, heading, distance, seed=seed, max_duration=float(max_duration_s))
    out = {"phantom": phantom, "amplitude_mm": amplitude_mm, "wavelength_mm": wavelength_mm, "friction": friction,
           "remedy": bool(remedy), "seed": seed, "max_error_mm": 1e3 * r.max_error, "rms_error_mm": 1e3 * r.rms_error,
           "reason": r.reason, "success": bool(r.success), "travelled_mm": 1e3 * r.travelled,
           "cleft_length_mm": 1e3 * float(ph.cleft.length), "nodes": r.n_nodes,
           "corrector_steps": r.total_corrections, "cycling_nodes": int(np.sum(r.cycling)),
           "cycling_x_mm": [float(1e3 * x) for x in r.path[r.cycling, 0]],
           "max_step_mm": float(1e3 * np.nanmax(r.step_lengths)) if np.isfinite(r.step_lengths).any() else None,
           "simulated_s": r.duration, "wall_s": r.wall_time}
    if keep:
        out.update(path_mm=1e3 * r.path, stiffness=r.stiffness, error_mm=None if r.error is None else 1e3 * r.error,
                   valid=r.valid.astype(bool), curve_mm=1e3 * np.asarray(ph.cleft.points))
    return out


CLEFT_ELLIPSE_POWER = 0.5
"""The cleft figures draw each in-plane stiffness ellipse with semi-axes proportional to sigma_i ** this
(sigma_i: the singular values of K's x-y block). The cleft's walls are 20 to 100 times stiffer across than
along it, so at a linear scale (power 1) every ellipse is a line; the square root keeps the soft axis visible."""


def _ellipse_axes(K, power: float):
    """(semi-axis 1, semi-axis 2, angle in degrees, singular values) of K's x-y block, before scaling."""
    import numpy as np

    U, sv, _ = np.linalg.svd(np.asarray(K)[:2, :2])
    return sv[0] ** power, sv[1] ** power, float(np.degrees(np.arctan2(U[1, 0], U[0, 0]))), sv


def cleft_figure(run: dict, title: str, error_profile: bool = True, ellipse_power: float = CLEFT_ELLIPSE_POWER):
    """Figs. 12 and 13: (a) the explored path with the in-plane stiffness ellipses, (b) the error profile.

    Panel (a) is drawn at equal x and y scale and sized to the path's extent. The
    ellipses' semi-axes are ``c * sigma_i ** ellipse_power`` with ``c`` chosen so the
    largest semi-axis is one node spacing; the legend states the scale.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Ellipse

    path, curve = np.asarray(run["path_mm"]), np.asarray(run["curve_mm"])
    K = np.asarray(run["stiffness"])
    finite = [k for k in K if np.all(np.isfinite(k))]
    smax = max([np.linalg.svd(k[:2, :2], compute_uv=False).max() for k in finite] or [1.0])
    step = float(np.median(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))) if len(path) > 1 else 1.0
    step = step if step > 0 else 1.0
    scale = step / max(smax, 1e-12) ** ellipse_power          # mm per (N/m) ** power
    pts = np.concatenate([curve[:, :2], path[:, :2]])
    pad = 1.3 * step
    x0, x1 = pts[:, 0].min() - pad, pts[:, 0].max() + pad
    y0, y1 = pts[:, 1].min() - pad, pts[:, 1].max() + pad
    with_error = error_profile and run.get("error_mm") is not None
    width_in = 12.0
    path_h = width_in * (y1 - y0) / (x1 - x0)
    err_h = 2.6 if with_error else 0.0
    fig = plt.figure(figsize=(width_in, path_h + err_h + 1.5), layout="constrained")
    gs = fig.add_gridspec(2 if with_error else 1, 1, height_ratios=[path_h, err_h] if with_error else [1])
    ax = fig.add_subplot(gs[0, 0])
    ax.set_label("path")
    ax.plot(curve[:, 0], curve[:, 1], "k--", lw=1.2, label="true cleft")
    ax.plot(path[:, 0], path[:, 1], "o-", color="tab:blue", ms=3, lw=1.0, label="explored path (nodes)")
    for p, k in zip(path, K, strict=False):
        if not np.all(np.isfinite(k)):
            continue
        a1, a2, angle, _ = _ellipse_axes(k, ellipse_power)
        ax.add_patch(Ellipse(p[:2], 2 * a1 * scale, 2 * a2 * scale, angle=angle, facecolor=(0.84, 0.15, 0.16, 0.18),
                             edgecolor="tab:red", lw=0.9))
    ref = (1.0 / scale) ** (1.0 / ellipse_power) / 1e3        # N/mm drawn as a 1 mm semi-axis
    if ellipse_power == 1:
        law = f"semi-axes = singular values of $K_{{xy}}$: {ref:.3g} N/mm -> 1 mm"
    else:
        law = (f"semi-axes $\\propto \\sigma^{{{ellipse_power:g}}}$ ($\\sigma$: singular values of $K_{{xy}}$):\n"
               f"{ref:.3g} N/mm -> 1 mm, {ref * 0.5 ** (1 / ellipse_power):.3g} N/mm -> 0.5 mm")
    proxy = Ellipse((0, 0), 1, 0.4, facecolor=(0.84, 0.15, 0.16, 0.18), edgecolor="tab:red", lw=0.9,
                    label=f"in-plane stiffness ellipse, {law}")
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + [proxy], fontsize=8, loc="best")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.grid(alpha=0.25)
    ax.set_title(f"(a) explored path and in-plane stiffness ellipses: {len(path)} nodes, {run['travelled_mm']:.0f} "
                 f"of {run['cleft_length_mm']:.0f} mm, ended by {run['reason']}", fontsize=10)
    if with_error:
        ax = fig.add_subplot(gs[1, 0])
        ax.set_label("error")
        err = np.asarray(run["error_mm"], dtype=float)
        valid = np.asarray(run["valid"], dtype=bool)
        ax.plot(path[:, 0], err, "-", color="0.6")
        ax.plot(path[valid, 0], err[valid], "o", color="tab:blue", ms=3, label="followed nodes")
        ax.axhline(1.5, color="tab:red", ls=":", label="paper: under 1.5 mm")
        ax.set_xlim(x0, x1)
        ax.set_ylim(bottom=0)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("distance to the true cleft [mm]")
        ax.set_title(f"(b) error profile: max {run['max_error_mm']:.2f} mm, RMS {run['rms_error_mm']:.2f} mm",
                     fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def _cleft_figure(ctx: Context, run: dict, name: str, title: str, error_profile: bool) -> None:
    ctx.figure(cleft_figure(run, title, error_profile), name)


def _run_cleft(ctx: Context) -> ExperimentResult:
    import numpy as np

    seeds = ctx.seeds(1 if ctx.quick else 3)
    fissure_runs = [{"phantom": "fissure", "friction": 0.3, "keep": True},
                    # the same without the remedy, up to just past the sticky stretch (x = 8-10 mm): it stalls
                    {"phantom": "fissure", "friction": 0.3, "remedy": False, "distance_mm": 14.0,
                     "max_duration_s": 150.0}]
    if ctx.quick:
        g = [{"phantom": "foam", "keep": True}] + fissure_runs
    else:
        g = [{"phantom": "foam", "amplitude_mm": a, "wavelength_mm": w, "keep": (a, w) == (5.0, 40.0)}
             for a in (2.5, 5.0, 7.5) for w in (30.0, 40.0, 60.0)]
        g += fissure_runs
    rows = ctx.sweep(cleft_point, g, seeds).values
    light_keys = [k for k in rows[0] if not k.endswith(("_mm", "stiffness", "valid")) or
                  k in ("max_error_mm", "rms_error_mm", "travelled_mm", "cleft_length_mm", "amplitude_mm",
                        "wavelength_mm", "cycling_x_mm", "max_step_mm")]
    light = [{k: r[k] for k in light_keys} for r in rows]
    head = [r for r in rows if r["phantom"] == "foam" and r["amplitude_mm"] == 5.0 and r["wavelength_mm"] == 40.0]
    fissure = [r for r in rows if r["phantom"] == "fissure" and r["remedy"]]
    stalled = [r for r in rows if r["phantom"] == "fissure" and not r["remedy"]]
    _cleft_figure(ctx, head[0], "fig12_cleft_foam.png",
                  "Fig. 12: following the sinusoidal cleft of the foam phantom (A = 5 mm, wavelength 40 mm)", True)
    if fissure:
        _cleft_figure(ctx, fissure[0], "fig13_cleft_kidney_fissure.png",
                      "Fig. 13: following the curved fissure of the kidney model (walls sticky at x = 8-10 mm)", True)
    max_err = [r["max_error_mm"] for r in head if _mean([r], "max_error_mm") is not None]
    rms_err = [r["rms_error_mm"] for r in head if _mean([r], "rms_error_mm") is not None]
    table = ("| cleft | seeds | max error [mm] | RMS error [mm] | travelled / length | cycling nodes (at x [mm]) | "
             "ended by |\n|---|---:|---:|---:|---:|---|---|\n")
    for p in g:
        match = {k: v for k, v in p.items() if k not in ("keep", "max_duration_s", "distance_mm")}
        match.setdefault("remedy", True)
        sel = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
        if p["phantom"] == "foam":
            label = f"foam, A {sel[0]['amplitude_mm']:g} mm, wavelength {sel[0]['wavelength_mm']:g} mm"
        else:
            label = "kidney fissure" + ("" if sel[0]["remedy"] else ", cycling remedy off")
        where = sorted({round(x) for r in sel for x in r["cycling_x_mm"]})
        cyc = f"{np.mean([r['cycling_nodes'] for r in sel]):.0f}" + (
            f" ({', '.join(f'{x:g}' for x in where)})" if where else "")
        length = sel[0]["cleft_length_mm"] if p.get("distance_mm") is None else p["distance_mm"]
        table += (f"| {label} | {len(sel)} | {_fmt_mean(sel, 'max_error_mm')} | {_fmt_mean(sel, 'rms_error_mm')} | "
                  f"{np.mean([r['travelled_mm'] for r in sel]):.0f} / {length:.0f} mm | {cyc} | "
                  f"{', '.join(sorted({r['reason'] for r in sel}))} |\n")
    cycling_text = ""
    if fissure and stalled:
        f0, s0 = fissure[0], stalled[0]
        cycling_text = (
            f" Fig. 13's cycling comes from the tissue: the fissure's walls stick to the probe (friction 0.3 at "
            f"x = 8-10 mm, 0.05 elsewhere), so a 1 mm predictor step drags them elastically and the corrector "
            f"returns the probe near the previous node. Without the remedy the follower stalls there "
            f"({s0['cycling_nodes']} cycling nodes, {s0['travelled_mm']:.1f} of 14 mm, ended by {s0['reason']}); "
            f"with it the step grows to {f0['max_step_mm']:.0f} mm where it cycles and the whole fissure is followed "
            f"({f0['cycling_nodes']} cycling nodes, ended by {f0['reason']}).")
    text = (f"Algorithm 2 in one compiled diagram (palpation with the paper's excitation, SVD of K, predictor, "
            f"admittance corrector), motion in the horizontal plane, inserted {CLEFT_START_DEPTH_MM:g} mm below the "
            f"surface at the cleft's start along its tangent. Each cleft is a slot whose walls are tissue: the probe "
            f"(6.5 mm sphere) feels the force of its penetration into them, and their stick-slip friction along the "
            f"cleft. Foam: standard-linear-solid relaxation on every axis (0.22 N relaxing to 0.15 N for a 1 mm step, "
            f"tau 0.5 s), walls 2 mm apart, friction 0.1. Errors are the distances of the followed nodes to the true "
            f"curve.{cycling_text}\n\n" + table)
    return ExperimentResult(
        values={"cleft.max_error_mm": float(np.mean(max_err)) if max_err else None,
                "cleft.rms_error_mm": float(np.mean(rms_err)) if rms_err else None},
        details={"seeds": seeds, "runs": light},
        notes={"cleft.max_error_mm": f"Foam cleft A = 5 mm, wavelength 40 mm, mean over {_n(len(seeds), 'seed')}."},
        text=text)


def _single_follow_cleft(params: dict, ctx: Context) -> ExperimentResult:
    distance = params["distance_mm"]
    if params["quick"]:
        distance = min(distance, 10.0)
    run = cleft_point(params["seed"], params["phantom"], params["amplitude_mm"], params["wavelength_mm"],
                      params["friction"], distance, params["mu_p_mm"], params["mu_c_mm"], params["eps_f"], keep=True)
    name = "fig12_cleft_foam.png" if params["phantom"] == "foam" else "fig13_cleft_kidney_fissure.png"
    _cleft_figure(ctx, run, name, f"Cleft following, {params['phantom']} phantom", True)
    numbers = {k: v for k, v in run.items() if not isinstance(v, __import__("numpy").ndarray)}
    text = (f"cleft following on the {params['phantom']} phantom: {run['nodes']} nodes, {run['travelled_mm']:.1f} of "
            f"{run['cleft_length_mm']:.1f} mm, ended by {run['reason']}\n"
            f"  error to the true cleft: max {run['max_error_mm']:.3f} mm, RMS {run['rms_error_mm']:.3f} mm; "
            f"{run['corrector_steps']} corrector steps, {run['cycling_nodes']} cycling nodes, "
            f"{run['simulated_s']:.0f} s simulated")
    return ExperimentResult(values=numbers, text=text)


EXPERIMENT = Experiment("cleft", "Cleft following by predictor-corrector (Figs. 12, 13)", _run_cleft, 30.0, 90.0)
SINGLE_RUNS = {"follow-cleft": Single("follow-cleft", _single_follow_cleft)}
