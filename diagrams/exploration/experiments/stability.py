"""The force loop's stability against the environment's stiffness (margins, critical stiffness, time runs).

Summary section ``stability``: the headline ``critical_stiffness_n_per_mm`` (default gains,
Brent's method; null when stable over the range) and, beside it, ``stable_up_to_n_per_mm``,
``range_n_per_mm``, ``default_gains`` and ``fast_gains`` (kp, ki; the fast set's
``critical_stiffness_n_per_mm``; each set's ``boundary_brackets_n_per_mm``, a list of
``[low, high]`` N/mm pairs that hold a stability boundary), ``boundary_bracket_rtol``
(the relative width the full run bisects those brackets to, null in the quick run, whose
brackets are the stiffness grid's neighbouring samples), ``margins`` (per stiffness) and
``time_domain`` (the nonlinear runs).
"""

from __future__ import annotations


from ..force_stability import (
    FAST_FORCE_KI, FAST_FORCE_KP, FORCE_KI, FORCE_KP, FORCE_SETPOINT, STIFFNESS_RANGE, boundary_bracket,
    critical_stiffness, margin_sweep, simulate,
)
from ..rig import ROBOT_MASS

from .base import Context, Experiment, ExperimentResult, Single

def _gains(name: str) -> tuple[float, float]:
    return (FORCE_KP, FORCE_KI) if name == "default" else (FAST_FORCE_KP, FAST_FORCE_KI)


BRACKET_RTOL = 2e-3
"""Relative width to which the full run bisects each stability boundary the stiffness grid brackets."""


def stability_task(kind: str, seed: int, stiffness: float | None = None, gains: str = "default",
                   rtol: float = 0.01, duration: float = 2.0, k_stable: float | None = None,
                   k_unstable: float | None = None) -> dict:
    """One piece of the force-loop study: ``margins`` at a stiffness (N/m, both gain sets),
    the ``critical`` stiffness of a gain set, a ``bracket`` of a boundary refined by bisection
    between ``k_stable`` and ``k_unstable`` to ``rtol``, or a nonlinear ``simulate`` run."""
    if kind == "bracket":
        kp, ki = _gains(gains)
        pair = boundary_bracket(k_stable, k_unstable, kp, ki, rtol=rtol)
        return {"kind": kind, "gains": gains, "bracket": [float(pair[0]), float(pair[1])], "rtol": rtol}
    if kind == "margins":
        sweep = margin_sweep([stiffness], gains=(_gains("default"), _gains("fast")))
        return {"kind": kind, "stiffness": stiffness,
                "points": {name: vars(pts[0]) for name, pts in zip(("default", "fast"), sweep.values())}}
    if kind == "critical":
        kp, ki = _gains(gains)
        return {"kind": kind, "gains": gains, "kp": kp, "ki": ki, "rtol": rtol,
                "critical": critical_stiffness(kp, ki, rtol=rtol)}
    kp, ki = _gains(gains)
    r = simulate(stiffness, kp, ki, duration=duration, seed=seed)
    return {"kind": kind, "gains": gains, "stiffness": stiffness, "t": r.t, "force": r.force,
            "growth": float(r.growth), "settled": bool(r.settled)}


def bracket_label(low: float, high: float) -> str:
    """``"a and b"`` with the fewest significant digits (3 or more) that tell the two ends apart."""
    for digits in range(3, 9):
        a, b = f"{low:.{digits}g}", f"{high:.{digits}g}"
        if a != b:
            break
    return f"{a} and {b}"


def grid_brackets(stiffness, stable) -> list[tuple[float, float]]:
    """Every stability boundary the samples bracket: ``(stable, unstable)`` neighbours (N/m), in order.

    ``stiffness`` ascending, ``stable`` a bool per sample; a change between neighbours is one bracket.
    """
    out = []
    for a, b, sa, sb in zip(stiffness[:-1], stiffness[1:], stable[:-1], stable[1:]):
        if bool(sa) != bool(sb):
            out.append((float(a), float(b)) if sa else (float(b), float(a)))
    return out


def bracketed_unstable_intervals(stiffness, stable, brackets) -> list[tuple[float, float]]:
    """The stiffness intervals (N/m) known unstable: from each bracket's unstable end to the next's, or the range's end.

    ``brackets``: ``(stable, unstable)`` pairs, one per change of ``stable`` along ``stiffness``
    (:func:`grid_brackets`, or those refined by bisection). Between the ends of a bracket the
    boundary is somewhere: that band is neither stable nor unstable here.
    """
    import numpy as np

    k = np.asarray(stiffness, dtype=float)
    edges = sorted(brackets, key=lambda pair: min(pair))
    out, start = [], (float(k[0]) if not bool(stable[0]) else None)
    for k_stable, k_unstable in edges:
        if k_unstable > k_stable:  # entering instability
            start = k_unstable
        elif start is not None:  # leaving it
            out.append((start, k_unstable))
            start = None
    if start is not None:
        out.append((start, float(k[-1])))
    return out


def sampled_unstable_intervals(stiffness, stable, critical=None):
    """The stiffness intervals where the closed loop is unstable, from samples and the first boundary.

    ``stiffness`` ascending, ``stable`` a bool per sample. A run of unstable
    samples extends to the sampled range's end when it reaches it, and
    otherwise to the boundary with its stable neighbour: ``critical`` where it
    lies in that bracket (the first stable-to-unstable change), else the
    geometric mean of the two samples. Returns a list of (low, high).
    """
    import numpy as np

    k = np.asarray(stiffness, dtype=float)
    ok = np.asarray(stable, dtype=bool)
    out, i, n = [], 0, len(k)

    def edge(a, b):
        if critical is not None and a <= critical <= b:
            return float(critical)
        return float(np.sqrt(a * b))

    while i < n:
        if ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and not ok[j + 1]:
            j += 1
        lo = float(k[0]) if i == 0 else edge(k[i - 1], k[i])
        hi = float(k[-1]) if j == n - 1 else edge(k[j], k[j + 1])
        out.append((lo, hi))
        i = j + 1
    return out


def stability_margins_figure(margins: list, crit: dict):
    """Gain and phase margins of the force loop against stiffness, for each gain set.

    Where a gain set's closed loop is unstable its phase-margin line is NaN
    (not interpolated through), its gain margin is drawn as hollow markers
    without a line, and the interval known unstable is shaded in both panels.
    A stability boundary is drawn as the bracket it is known to (a band between
    a stable and an unstable stiffness, gid ``"boundary <name>"``), not as a
    point: ``crit[name]["brackets"]`` (``(stable, unstable)`` pairs refined by
    bisection to ``crit[name]["bracket_rtol"]``) when given, else the
    neighbouring samples of the grid; the unstable shading starts at each
    bracket's unstable end.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ks = np.array([m["stiffness"] for m in margins]) / 1e3
    order = np.argsort(ks)
    ks = ks[order]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, layout="constrained")
    ax1.set_label("gain margin")
    ax2.set_label("phase margin")
    shades = {"default": "tab:blue", "fast": "tab:orange"}
    for name, style in (("default", "o-"), ("fast", "s--")):
        pts = [margins[i]["points"][name] for i in order]
        stable = np.array([bool(p["stable"]) for p in pts])
        gm = np.array([p["gain_margin_db"] for p in pts], dtype=float)
        pm = np.array([p["phase_margin_deg"] for p in pts], dtype=float)
        kp, ki = crit[name]["kp"], crit[name]["ki"]
        who = "default" if name == "default" else "faster"
        label = f"{who} PI (kp {kp:g}, ki {ki:g}/s)"
        color = shades[name]
        line1, = ax1.semilogx(ks, np.where(stable, gm, np.nan), style, color=color, label=label)
        line2, = ax2.semilogx(ks, np.where(stable, pm, np.nan), style, color=color, label=label)
        line1.set_gid(f"gain margin {name}")
        line2.set_gid(f"phase margin {name}")
        if not stable.all():
            ax1.semilogx(ks[~stable], gm[~stable], style[0], color=color, mfc="none", ls="none",
                         label=f"{who} PI, closed loop unstable (gain margin < 0 dB)")
        brackets = crit[name].get("brackets") or grid_brackets(ks * 1e3, stable)
        rtol = crit[name].get("bracket_rtol") if crit[name].get("brackets") else None
        how = f"bisection to {rtol * 100:g} %" if rtol else f"bracket of the {len(ks)}-point grid"
        for i, (k_stable, k_unstable) in enumerate(brackets):
            a, b = sorted((k_stable, k_unstable))
            for ax in (ax1, ax2):
                band = ax.axvspan(a / 1e3, b / 1e3, facecolor=(0.84, 0.15, 0.16, 0.3), edgecolor="tab:red", lw=0.8,
                                  label=(f"stability boundary of the {who} PI: between "
                                         f"{bracket_label(a / 1e3, b / 1e3)} N/mm ({how})"
                                         if ax is ax1 and i == 0 else None))
                band.set_gid(f"boundary {name}")
        for lo, hi in bracketed_unstable_intervals(ks * 1e3, stable, brackets):
            for ax in (ax1, ax2):
                span = ax.axvspan(lo / 1e3, hi / 1e3, color=color, alpha=0.15, hatch="//", lw=0,
                                  label=(f"{who} PI unstable: {lo / 1e3:.3g} to {hi / 1e3:.3g} N/mm"
                                         if ax is ax1 else None))
                span.set_gid(f"unstable {name}")
            ax2.text(np.sqrt(lo * hi) / 1e3, 0.5, f"{who} PI:\nclosed loop\nunstable", transform=ax2.get_xaxis_transform(),
                     ha="center", va="center", fontsize=9, color=color,
                     bbox={"facecolor": "white", "edgecolor": color, "alpha": 0.85})
    ax1.axhline(0, color="k", lw=0.8)
    ax2.axhline(0, color="k", lw=0.8)
    ax1.set_ylabel("gain margin [dB]")
    ax2.set_ylabel("phase margin [deg]")
    ax2.set_xlabel("environment stiffness [N/mm]")
    ax1.legend(fontsize=8, loc="upper right")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
    ax1.set_title("Margins of the 1 kHz force loop (hybrid controller in contact, sensor-chain delay) against\n"
                  "environment stiffness, liver-like to silicone-like; shaded: closed loop unstable (no phase margin)",
                  fontsize=10)
    return fig


def stability_time_figure(sims: list, setpoint: float):
    """The nonlinear diagram's filtered normal force just below and just above the predicted boundary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    for r in sims:
        ax.plot(r["t"], r["force"], label=f"{r['stiffness'] / 1e3:.3g} N/mm ({r['gains']} PI): "
                                            f"{'settles' if r['settled'] else 'grows'} (x{r['growth']:.2f})")
    ax.axhline(setpoint, color="k", lw=0.8, ls=":", label=f"setpoint {setpoint:g} N")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("filtered normal force [N]")
    ax.set_title("Nonlinear diagram just below and just above the predicted boundary", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _stability_figures(ctx: Context, margins: list, crit: dict, sims: list, setpoint: float) -> None:
    ctx.figure(stability_margins_figure(margins, crit), "stability_margins.png")
    if sims:
        ctx.figure(stability_time_figure(sims, setpoint), "stability_time_response.png")


def _brackets_mm(crit: dict) -> list[list[float]]:
    """A gain set's boundaries as sorted ``[low, high]`` pairs in N/mm."""
    return [sorted([a / 1e3, b / 1e3]) for a, b in crit["brackets"]]


def _bracket_text(crit: dict, samples: int) -> str:
    parts = []
    for name, who in (("default", "default"), ("fast", "faster")):
        for lo, hi in _brackets_mm(crit[name]):
            how = (f"bisected to {crit[name]['bracket_rtol'] * 100:g} %" if crit[name]["bracket_rtol"]
                   else f"the {samples}-point grid's bracket")
            parts.append(f"the {who} PI's boundary lies between {bracket_label(lo, hi)} N/mm ({how})")
    return (" The figure draws each boundary as its bracket: " + "; ".join(parts) + ".") if parts else ""


def _run_stability(ctx: Context) -> ExperimentResult:
    import numpy as np
    lo, hi = STIFFNESS_RANGE
    ks = np.geomspace(lo, hi, 7 if ctx.quick else 25)
    rtol = 0.02 if ctx.quick else 0.002
    g = [{"kind": "margins", "stiffness": float(k)} for k in ks]
    g += [{"kind": "critical", "gains": name, "rtol": rtol} for name in ("default", "fast")]
    values = ctx.sweep(stability_task, g, [ctx.seed]).values
    margins = sorted((v for v in values if v["kind"] == "margins"), key=lambda v: v["stiffness"])
    crit = {v["gains"]: v for v in values if v["kind"] == "critical"}
    sampled = [m["stiffness"] for m in margins]
    for name in ("default", "fast"):
        crit[name]["grid_brackets"] = grid_brackets(sampled, [m["points"][name]["stable"] for m in margins])
    refine = [] if ctx.quick else [
        {"kind": "bracket", "gains": name, "k_stable": a, "k_unstable": b, "rtol": BRACKET_RTOL}
        for name in ("default", "fast") for a, b in crit[name]["grid_brackets"]]
    sims_grid = []
    for name in ("default", "fast"):
        kc = crit[name]["critical"]
        if kc is not None:
            sims_grid += [{"kind": "simulate", "gains": name, "stiffness": kc * f} for f in (0.8, 1.25)]
        else:
            sims_grid.append({"kind": "simulate", "gains": name, "stiffness": float(hi)})
    second = ctx.sweep(stability_task, sims_grid + refine, [ctx.seed]).values
    sims = [v for v in second if v["kind"] == "simulate"]
    for name in ("default", "fast"):
        refined = [tuple(v["bracket"]) for v in second if v["kind"] == "bracket" and v["gains"] == name]
        crit[name]["brackets"] = refined if refine else crit[name]["grid_brackets"]
        crit[name]["bracket_rtol"] = BRACKET_RTOL if refine else None
    _stability_figures(ctx, margins, crit, sims, FORCE_SETPOINT)
    default, fast = crit["default"], crit["fast"]
    confirm = []
    for r in sims:
        confirm.append(f"{r['stiffness'] / 1e3:.3g} N/mm with the {r['gains']} PI "
                       f"{'settles' if r['settled'] else 'oscillates with a growing amplitude'} "
                       f"(late / early error amplitude {r['growth']:.2f})")
    gm = [m["points"]["default"]["gain_margin_db"] for m in margins]
    pm = [m["points"]["default"]["phase_margin_deg"] for m in margins]
    head = None if default["critical"] is None else default["critical"] / 1e3
    text = (
        f"The force loop of the hybrid controller (PI on the filtered normal force, setpoint {FORCE_SETPOINT:g} N, "
        f"robot {ROBOT_MASS:g} kg, computed torque at 1 kHz, the sensor chain's 18.4 ms delay) in contact with a "
        f"Kelvin-Voigt tissue, linearized lifted to 1 kHz and cut at the PI's input, over {len(ks)} stiffnesses from "
        f"{lo / 1e3:g} to {hi / 1e3:g} N/mm. "
        + (f"With the default PI (kp {default['kp']:g}, ki {default['ki']:g}/s) the loop is stable over the whole "
           f"range (gain margin {min(gm):.1f} to {max(gm):.1f} dB, phase margin at least {min(pm):.0f} deg)."
           if default["critical"] is None else
           f"With the default PI the loop loses stability at {default['critical'] / 1e3:.3g} N/mm.")
        + (f" The faster PI (kp {fast['kp']:g}, ki {fast['ki']:g}/s) loses stability at "
           f"{fast['critical'] / 1e3:.3g} N/mm (Brent's method on the closed loop's spectral radius, to "
           f"{fast.get('rtol', rtol) * 100:g} %)." if fast["critical"] is not None else
           " The faster PI is stable over the range too.")
        + _bracket_text(crit, len(ks))
        + " In the time domain, " + "; ".join(confirm) + "."
    )
    try:
        from palpate.blocks.paper import hybrid as _control

        text += (f" The hybrid controller's defaults (palpate.blocks.paper.hybrid): force_kp {_control.FORCE_KP:g}, "
                 f"force_ki {_control.FORCE_KI:g}/s.")
    except AttributeError:
        pass
    note = ("Stable over the whole range with the default gains." if head is None else "")
    if fast["critical"] is not None:
        note += f" The faster PI (kp {fast['kp']:g}, ki {fast['ki']:g}) loses stability at {fast['critical'] / 1e3:.3g} N/mm."
    return ExperimentResult(
        values={"stability.critical_stiffness_n_per_mm": head},
        details={"stable_up_to_n_per_mm": hi / 1e3 if head is None else head,
                 "range_n_per_mm": [lo / 1e3, hi / 1e3],
                 "default_gains": {"kp": default["kp"], "ki": default["ki"],
                                   "boundary_brackets_n_per_mm": _brackets_mm(default)},
                 "fast_gains": {"kp": fast["kp"], "ki": fast["ki"],
                                "critical_stiffness_n_per_mm": None if fast["critical"] is None else fast["critical"] / 1e3,
                                "boundary_brackets_n_per_mm": _brackets_mm(fast)},
                 "boundary_bracket_rtol": fast["bracket_rtol"],
                 "margins": [{"stiffness_n_per_mm": m["stiffness"] / 1e3,
                              **{f"{name}_{k}": v for name, p in m["points"].items() for k, v in p.items()
                                 if k != "stiffness"}} for m in margins],
                 "time_domain": [{k: r[k] for k in ("gains", "stiffness", "growth", "settled")} for r in sims]},
        notes={"stability.critical_stiffness_n_per_mm": note.strip()}, text=text)


EXPERIMENT = Experiment("stability", "Force-loop stability against environment stiffness", _run_stability, 25.0, 30.0)
SINGLE_RUNS: dict[str, Single] = {}
