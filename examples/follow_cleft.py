"""Following a cleft (paper Algorithm 2, Figs. 12 and 13) in pictures.

    python examples/follow_cleft.py [output directory, default out/follow_cleft] [--quick]

Writes into the output directory (created if needed):

- ``fig12_foam.png``: the foam phantom with its sinusoidal cut (amplitude 5 mm,
  wavelength 40 mm, stress relaxation 0.22 -> 0.15 N, tau 0.5 s): (b) the
  explored path against the true cleft with the stiffness ellipses estimated
  at every node, (c) the error profile along the feature (the paper: under
  1.5 mm everywhere), (d) the probe's trajectory around three nodes
  (palpation, predictor, corrector).
- ``fig13_kidney.png``: the kidney-like fissure; its walls stick to the probe
  for 8 <= x <= 10 mm (friction 0.3 there, 0.05 elsewhere). Path and ellipses without the cycling
  remedy (the follower stalls there, closely packed ellipses, as in the paper)
  and with it (a doubled step breaks the friction), and the progress per node.
- ``failure_boundary.png``: the geometric model (exact K and wall forces) on
  sines of growing curvature and on sharp corners, and the end of the cleft.

Every path in the first two figures comes from one compiled diagram per tissue
running the whole loop: insertion, per node the paper's excitation (0.1 mm peak
to peak, 0.8 / 0.9 / 1.0 Hz, 5 s) through the simulated force sensor and its
filter chain into the impedance RLS, the SVD of K, predictor and corrector.
``--quick`` shortens the paths (for a smoke test).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from palpate.diagrams.exploration.cleft import (
    CleftFollower,
    CleftSettings,
    follow_cleft_model,
    phantom_start,
    phantom_tissue,
)
from palpate.plants.cleft import Cleft
from palpate.plants.phantoms import foam_cleft, kidney_fissure

MM = 1e-3


def ellipses(ax, result, scale, color="tab:blue", highlight=(), lw=0.8):
    """The in-plane stiffness ellipses (Eq. 19 restricted to the plane) at every palpated node.

    Semi-axes: the singular values of K restricted to the xy plane, along the
    right singular vectors, drawn at ``scale`` mm per N/m.
    """
    from matplotlib.patches import Ellipse

    for i, (p, K) in enumerate(zip(result.path, result.stiffness)):
        if not np.all(np.isfinite(K)):
            continue
        _, s, vt = np.linalg.svd(K[:, :2])  # K Q, Q = [e_x e_y]
        angle = np.degrees(np.arctan2(vt[0, 1], vt[0, 0]))
        hl = i in highlight
        ax.add_patch(Ellipse((1e3 * p[0], 1e3 * p[1]), 2 * scale * s[0], 2 * scale * s[1], angle=angle,
                             fill=False, ec="tab:red" if hl else color, lw=2.0 if hl else lw,
                             alpha=1.0 if hl else 0.8))


def _save(fig, path: Path, *, dpi: int, title: str) -> Path:
    """Title ``fig``, lay it out, write it to ``path`` (PNG at ``dpi``), close it; returns ``path``."""
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def fig12(out: Path, quick: bool) -> dict:
    import matplotlib.pyplot as plt

    foam = foam_cleft()
    tissue = phantom_tissue(foam, friction=0.1)
    start, heading = phantom_start(foam, depth=2 * MM)
    t0 = time.perf_counter()
    follower = CleftFollower(tissue)
    compile_s = time.perf_counter() - t0
    distance = 8 * MM if quick else foam.cleft.length - 1.5 * MM  # 45.6 mm of arclength along the sine
    r = follower.run(start, heading, distance, seed=0, log=["rig.p_world", "rig.ctrl.sm.mode"], log_every=5)
    print(f"fig 12 (foam): {r.summary()}; compile {compile_s:.1f} s, run {r.wall_time:.1f} s")

    fig = plt.figure(figsize=(12, 8.5))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.25, 1], width_ratios=[2.2, 1])
    ax = fig.add_subplot(gs[0, :])
    curve = foam.cleft.points
    ax.plot(1e3 * curve[:, 0], 1e3 * curve[:, 1], "-", color="0.6", lw=6, alpha=0.35,
            label="true cleft (2 mm wide seam)")
    ax.plot(1e3 * curve[:, 0], 1e3 * curve[:, 1], "-", color="0.3", lw=0.8)
    ax.plot(1e3 * r.path[:, 0], 1e3 * r.path[:, 1], "o-", color="tab:blue", ms=3, lw=1.2, label="explored path (nodes)")
    pred = r.predicted[np.all(np.isfinite(r.predicted), axis=1)]
    ax.plot(1e3 * pred[:, 0], 1e3 * pred[:, 1], "x", color="tab:orange", ms=4, label="predictor targets")
    ellipses(ax, r, scale=0.4 / 150.0)
    ax.plot([], [], color="tab:blue", lw=0.8, label="stiffness ellipse (0.4 mm per 150 N/m)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(f"(b) foam phantom, sinusoidal cut: {r.n_nodes} nodes, mu_p = 1 mm, "
                 f"max error {1e3 * r.max_error:.3f} mm")
    ax.legend(fontsize=8, loc="lower left", ncol=2)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[1, 0])
    ax.plot(1e3 * r.path[:, 0], 1e3 * r.error, "o-", ms=3, label="node error (distance to the cut)")
    pe = np.isfinite(r.predicted_error)
    ax.plot(1e3 * r.predicted[pe, 0], 1e3 * r.predicted_error[pe], "x", color="tab:orange", ms=4,
            label="after the predictor, before correction")
    ax.axhline(1.5, color="tab:red", ls="--", lw=1, label="paper: < 1.5 mm everywhere")
    ax.axhline(1e3 * r.settings.eps_f / foam.equilibrium_stiffness, color="tab:green", ls=":", lw=1,
               label="corrector tolerance eps_f / k_wall")
    ax.set_yscale("log")
    ax.set_ylim(1e-4, 3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("error [mm]")
    ax.set_title(f"(c) error profile: max {1e3 * r.max_error:.3f} mm, rms {1e3 * r.rms_error:.3f} mm")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")

    ax = fig.add_subplot(gs[1, 1])
    log = r.log
    xy = 1e3 * log["rig.p_world"][:, :2]
    mode = log["rig.ctrl.sm.mode"][:, 0]
    names = follower.sm.modes
    # one predictor-corrector cycle: the node reached with the most corrector steps
    i = int(np.nanargmax(np.where(r.followed, r.corrections, -1)))
    centre = 1e3 * r.path[i, :2]
    half = 0.45
    box = np.all(np.abs(xy - centre) < half, axis=1)
    for name, color in (("palpate", "tab:green"), ("predict", "tab:orange"), ("correct", "tab:purple"),
                        ("settle", "0.4"), ("check", "0.4")):
        sel = box & (mode == names.index(name))
        if sel.any():
            ax.plot(xy[sel, 0], xy[sel, 1], ".", ms=2, color=color, label=name)
    ax.plot(1e3 * curve[:, 0], 1e3 * curve[:, 1], "-", color="0.5", lw=0.8)
    near = np.all(np.abs(1e3 * r.path[:, :2] - centre) < half, axis=1)
    ax.plot(1e3 * r.path[near, 0], 1e3 * r.path[near, 1], "o", color="tab:red", ms=6, mfc="none", label="nodes")
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(f"(d) node {i}: predictor, {int(r.corrections[i])} corrector steps,\n"
                 f"palpation (0.1 mm p-p)", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)
    png = _save(fig, out / "fig12_foam.png", dpi=120,
                title="Fig. 12: deep-feature exploration in the foam phantom (simulated: sensor, RLS, robot)")
    return dict(png=png, result=r, compile_s=compile_s)


def fig13(out: Path, quick: bool) -> dict:
    import matplotlib.pyplot as plt

    t0 = time.perf_counter()
    kidney = kidney_fissure()
    build_s = time.perf_counter() - t0
    tissue = phantom_tissue(kidney, friction=0.3)  # the fissure's walls bring their own friction, sticky at 8-10 mm
    start, heading = phantom_start(kidney, depth=1.5 * MM)
    follower = CleftFollower(tissue, CleftSettings())
    distance = 14 * MM if quick else 31 * MM
    runs = {}
    for remedy in (False, True):
        follower.set(remedy=remedy)
        r = follower.run(start, heading, distance, seed=1, max_duration=150.0)  # without the remedy it stalls
        runs[remedy] = r
        print(f"fig 13 (kidney, remedy {'on' if remedy else 'off'}): {r.summary()}")

    fig, axes = plt.subplots(3, 1, figsize=(11, 11), gridspec_kw=dict(height_ratios=[1, 1, 0.8]))
    curve = kidney.cleft.points
    for ax, remedy in zip(axes[:2], (False, True)):
        r = runs[remedy]
        ax.axvspan(8, 10, color="tab:orange", alpha=0.15, label="the walls stick to the probe (friction 0.3)")
        ax.plot(1e3 * curve[:, 0], 1e3 * curve[:, 1], "-", color="0.6", lw=5, alpha=0.35, label="fissure")
        ax.plot(1e3 * r.path[:, 0], 1e3 * r.path[:, 1], "o-", color="tab:blue", ms=2, lw=1, label="path")
        n = r.n_nodes
        highlight = (2, n // 2, n - 2) if n > 4 else ()
        ellipses(ax, r, scale=0.35 / 40.0, highlight=highlight)
        ax.set_aspect("equal")
        ax.set_xlim(-1.5, 32)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        label = ("without the cycling remedy (the paper's algorithm)" if not remedy
                 else "with the remedy: larger predictor step when cycling")
        ax.set_title(f"{label}: {n} nodes, {int(r.cycling.sum())} cycling, progress {1e3 * r.travelled:.1f} mm, "
                     f"reason {r.reason}", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
        ax.grid(alpha=0.3)
    ax = axes[2]
    for remedy, style in ((True, "s-"), (False, "o-")):
        r = runs[remedy]
        ax.plot(1e3 * r.path[:, 0], np.r_[np.nan, 1e3 * np.linalg.norm(np.diff(r.path[:, :2], axis=0), axis=1)],
                style, ms=3, label=f"remedy {'on' if remedy else 'off'}")
    ax.axvspan(8, 10, color="tab:orange", alpha=0.15)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("node-to-node distance [mm]")
    ax.set_title("progress per cycle (ellipses packed where it is small)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    png = _save(fig, out / "fig13_kidney.png", dpi=120,
                title="Fig. 13: exploring a kidney-like fissure with friction (ellipses 0.35 mm per 40 N/m; "
                      "three highlighted)")
    return dict(png=png, runs=runs, build_s=build_s)


def _dense_corner(angle_deg, leg=8 * MM, spacing=0.05 * MM):
    a = np.radians(angle_deg)
    u = np.linspace(0.0, leg, int(round(leg / spacing)) + 1)
    pts = np.r_[np.c_[u, np.zeros_like(u)], np.c_[leg + u[1:] * np.cos(a), u[1:] * np.sin(a)]]
    return Cleft(pts, width=2 * MM, wall_stiffness=150.0)


def failure_boundary(out: Path, quick: bool) -> dict:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    ax = axes[0]
    wavelength = 10 * MM
    amps = np.geomspace(0.3, 8.0, 6 if quick else 14) * MM
    for mu_p, color in ((0.5 * MM, "tab:blue"), (1 * MM, "tab:orange"), (2 * MM, "tab:green")):
        node, pred, radii = [], [], []
        for A in amps:
            foam = foam_cleft(amplitude=A, wavelength=wavelength, length=20 * MM)
            r = follow_cleft_model(foam.cleft, [0, 0, -2 * MM], [1, 0, 0], foam.cleft.length - 1.5 * MM,
                                   mu_p=mu_p)
            radii.append(wavelength ** 2 / (4 * np.pi ** 2 * A))
            node.append(r.max_error if r.success else np.nan)
            pred.append(np.nanmax(r.predicted_error) if r.success else np.nan)
        radii = np.array(radii)
        ax.loglog(1e3 * radii, 1e3 * np.array(pred), "o-", color=color, ms=4,
                  label=f"mu_p = {1e3 * mu_p:g} mm: after the predictor")
        ax.loglog(1e3 * radii, 1e3 * np.array(node), "s:", color=color, ms=3, label="   nodes (after the corrector)")
        ax.loglog(1e3 * radii, 1e3 * (mu_p ** 2 / (2 * radii) + 0.067 * MM), "-", color=color, lw=0.6, alpha=0.6)
    ax.axhline(1.0, color="0.5", ls="--", lw=1, label="half the cleft width")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.set_xticks([0.3, 1.0, 3.0, 8.0])
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("smallest radius of curvature R of the sine [mm]")
    ax.set_ylabel("max error [mm]")
    ax.set_title("sines (wavelength 10 mm): thin lines mu_p^2 / 2R + eps_f / k", fontsize=9)
    ax.legend(fontsize=6, ncol=1)
    ax.grid(alpha=0.3, which="both")

    ax = axes[1]
    angles = np.arange(15, 180, 15 if quick else 7.5)
    for mu_p in (0.5 * MM, 1 * MM, 2 * MM):
        covered = []
        for a in angles:
            c = _dense_corner(a)
            r = follow_cleft_model(c, [1 * MM, 0, -1.5 * MM], [1, 0, 0], c.length - 1.5 * MM, mu_p=mu_p)
            s = c.closest(r.path[r.followed, :2]).arclength
            covered.append((s.max() - 1 * MM) / (c.length - 1 * MM))
        ax.plot(angles, covered, "o-", ms=3, label=f"mu_p = {1e3 * mu_p:g} mm")
    ax.axhline(0.5, color="0.5", ls=":", lw=1)
    ax.text(20, 0.52, "corner", fontsize=8, color="0.4")
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("corner angle (turn) [deg]")
    ax.set_ylabel("share of the cleft followed")
    ax.set_title("two 8 mm legs meeting at a corner", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[2]
    foam = foam_cleft(amplitude=5 * MM, wavelength=40 * MM, length=20 * MM)
    r = follow_cleft_model(foam.cleft, [0, 0, -2 * MM], [1, 0, 0], 40 * MM)
    curve = foam.cleft.points
    ax.plot(1e3 * curve[:, 0], 1e3 * curve[:, 1], "-", color="0.6", lw=5, alpha=0.35, label="cleft (ends at x = 20 mm)")
    ax.plot(1e3 * r.path[:, 0], 1e3 * r.path[:, 1], "o-", ms=3, label="path")
    cyc = r.cycling
    ax.plot(1e3 * r.path[cyc, 0], 1e3 * r.path[cyc, 1], "s", mfc="none", ms=9, color="tab:red",
            label="cycling detected (step doubled)")
    ax.plot(1e3 * r.path[-1, 0], 1e3 * r.path[-1, 1], "X", color="k", ms=9, label=f"last node: {r.reason}")
    ax.set_xlim(16, 23)
    ax.set_ylim(-3.5, 1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title("the end of the cleft", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    png = _save(fig, out / "failure_boundary.png", dpi=110,
                title="Failure boundary of the predictor-corrector (quasi-static geometric model, exact K)")
    return dict(png=png)


def main(argv=None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    args = list(sys.argv[1:] if argv is None else argv)
    quick = "--quick" in args
    args = [a for a in args if a != "--quick"]
    out = Path(args[0]) if args else Path("out") / "follow_cleft"
    out.mkdir(parents=True, exist_ok=True)
    done = {"fig12": fig12(out, quick), "fig13": fig13(out, quick), "failure": failure_boundary(out, quick)}
    for item in done.values():
        print(f"wrote {item['png']}")
    return done


if __name__ == "__main__":
    main()
