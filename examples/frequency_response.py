"""Frequency and stability analysis of the 1 kHz force loop against the environment's stiffness.

The hybrid controller's force loop (``palpate.diagrams.exploration.force_stability``: the rig's robot,
Kelvin-Voigt tissue and sensor chain around PI force control) is linearized at 1 kHz around its contact
equilibrium for stiffnesses from liver-like 10 N/m to silicone-like 5000 N/m. The example prints
the gain and phase margins for the recommended gains and for a faster PI, finds the stiffness at
which the faster PI loses stability, confirms it by simulating the nonlinear diagram just below and
just above it, and draws three figures (PNG, into ``--out``, default the current directory)::

    force_loop_margins.png    gain and phase margins against stiffness, both PIs
    force_loop_bode.png       python-control's Bode plot of the loop at the range's ends, with margins
    force_loop_boundary.png   the measured force just below and just above the critical stiffness

Run: ``python examples/frequency_response.py [--out DIR] [--quick]`` (about a minute; ``--quick``
uses fewer stiffnesses).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import control  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from palpate.diagrams.exploration import force_stability as fl  # noqa: E402

GAINS = {"recommended": (fl.FORCE_KP, fl.FORCE_KI), "fast": (fl.FAST_FORCE_KP, fl.FAST_FORCE_KI)}


def _table(name: str, gains, points) -> None:
    kp, ki = gains
    print(f"\n{name} PI: kp = {kp:g} N/N, ki = {ki:g} 1/s  (normal damping {fl.NORMAL_DAMPING:g} N s/m)")
    print(f"{'k [N/mm]':>9} {'GM [dB]':>8} {'at [Hz]':>8} {'PM [deg]':>9} {'at [Hz]':>8} {'max|pole|':>10}  stable")
    for p in points:
        print(f"{p.stiffness * 1e-3:9.3f} {p.gain_margin_db:8.1f} {p.phase_crossover_hz:8.2f} "
              f"{p.phase_margin_deg:9.1f} {p.gain_crossover_hz:8.3f} {p.spectral_radius:10.6f}  "
              f"{'yes' if p.stable else 'NO'}")
    gm = min(points, key=lambda p: p.gain_margin_db)
    pm = min(points, key=lambda p: p.phase_margin_deg)
    print(f"worst: GM {gm.gain_margin_db:.1f} dB at {gm.stiffness:g} N/m, PM {pm.phase_margin_deg:.1f} deg at "
          f"{pm.stiffness:g} N/m; stable everywhere: {all(p.stable for p in points)}")


def main(out_dir: str | Path = ".", quick: bool = False) -> dict:
    """Run the study; returns the sweep, the critical stiffness and the two confirming runs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ks = np.geomspace(*fl.STIFFNESS_RANGE, 8 if quick else 25)
    sweep = fl.margin_sweep(ks, gains=list(GAINS.values()))
    for name, gains in GAINS.items():
        _table(name, gains, sweep[gains])

    kp, ki = GAINS["fast"]
    k_crit = fl.critical_stiffness(kp, ki)
    print(f"\nfast PI: the loop loses stability at k = {k_crit:.0f} N/m ({k_crit * 1e-3:.3f} N/mm)")
    runs = {}
    for factor in (0.8, 1.25):
        k = factor * k_crit
        run = fl.simulate(k, kp, ki, duration=3.0)
        rho = fl.spectral_radius(k, kp, ki)
        runs[factor] = run
        print(f"  nonlinear run at {k:.0f} N/m ({factor:g} x): error envelope x{run.growth:.2f} over 1.5 s "
              f"(linearization predicts x{rho ** 1500:.2f}): {'settles' if run.settled else 'grows'}")
    recommended = GAINS["recommended"]
    print(f"\nrecommended: FORCE_KP = {recommended[0]:g}, FORCE_KI = {recommended[1]:g} 1/s with "
          f"NORMAL_DAMPING = {fl.NORMAL_DAMPING:g} N s/m; fast PI critical stiffness {k_crit:.0f} N/m")

    # margins against stiffness
    fig, (ax_gm, ax_pm) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for name, gains in GAINS.items():
        pts = sweep[gains]
        label = f"{name}: kp={gains[0]:g}, ki={gains[1]:g}/s"
        ax_gm.semilogx([p.stiffness * 1e-3 for p in pts], [p.gain_margin_db for p in pts], "o-", label=label)
        ax_pm.semilogx([p.stiffness * 1e-3 for p in pts],  # no phase margin where the closed loop is unstable
                       [p.phase_margin_deg if p.stable else np.nan for p in pts], "o-", label=label)
    for ax in (ax_gm, ax_pm):
        ax.axvline(k_crit * 1e-3, color="k", ls=":", label=f"fast PI unstable above {k_crit * 1e-3:.2f} N/mm")
        ax.axvspan(k_crit * 1e-3, fl.STIFFNESS_RANGE[1] * 1e-3, color="tab:orange", alpha=0.08)
        ax.axhline(0.0, color="r", lw=0.8)
        ax.grid(True, which="both", alpha=0.3)
    ax_gm.set_ylabel("gain margin [dB]")
    ax_pm.set_ylabel("phase margin [deg]")
    ax_pm.set_xlabel("environment stiffness [N/mm]")
    ax_gm.legend(fontsize=8)
    ax_gm.set_title(f"1 kHz force loop, setpoint {fl.FORCE_SETPOINT} N, damping {fl.NORMAL_DAMPING:g} N s/m")
    fig.tight_layout()
    fig.savefig(out / "force_loop_margins.png", dpi=120)
    plt.close(fig)

    # python-control's Bode plot of the loop at the ends of the range, with margins, in dB over Hz
    loops = [fl.loop_transfer(k, *recommended) for k in fl.STIFFNESS_RANGE]
    for L, k in zip(loops, fl.STIFFNESS_RANGE):
        L.name = f"L_{k:g}_N_per_m"
    omega = np.pi / fl.CONTROL_PERIOD * np.logspace(-4.5, -0.001, 1500)
    plt.figure(figsize=(7, 6))
    control.bode_plot(loops, omega, display_margins=True, dB=True, Hz=True,
                      title="loop transfer at 10 and 5000 N/m (recommended PI)")
    plt.savefig(out / "force_loop_bode.png", dpi=120)
    plt.close("all")

    # the boundary in the time domain
    fig, ax = plt.subplots(figsize=(7, 4))
    for factor, run in runs.items():
        ax.plot(run.t, run.force, label=f"{factor:g} x k_crit = {run.stiffness:.0f} N/m")
    ax.axhline(fl.FORCE_SETPOINT, color="k", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("filtered normal force [N]")
    ax.set_title(f"fast PI (kp={kp:g}, ki={ki:g}/s) just below and above its critical stiffness")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "force_loop_boundary.png", dpi=120)
    plt.close(fig)
    return {"sweep": sweep, "critical_stiffness": k_crit, "runs": runs}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=".", help="directory for the PNG figures (default: current directory)")
    parser.add_argument("--quick", action="store_true", help="fewer stiffnesses")
    args = parser.parse_args()
    main(args.out, args.quick)
