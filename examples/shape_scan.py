"""Shape scanning of the kidney lobe, raster against cycloid (paper Figs. 2, 3, 9, 10).

    python examples/shape_scan.py [--friction 0.2] [--seed 1] [--out out/shape_scan] [--study]

Scans plants.phantoms.kidney_lobe() with both patterns under hybrid force-motion
control (a-priori normal with the paper's error statistics, 0.075 N, 2 mm line
spacing, a = 1/pi mm, b = 2 mm), prints the errors and writes the figure
``shape_scan.png`` into the output folder (default ``out/shape_scan`` under the
repository). ``--study`` also runs the comparison over friction 0.02-0.3 and
three noise seeds and prints its table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from palpate.diagrams.exploration import direction_asymmetry, pattern_study, shape_scan  # noqa: E402
from palpate.diagrams.exploration.shape import MOTION_FORCE_THRESHOLD, SLOPE_BINS  # noqa: E402
from palpate.plants.phantoms import KIDNEY_STIFFNESS, kidney_lobe  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "out" / "shape_scan"
MM = 1e3


def scan_both(friction: float, seed: int):
    lobe = kidney_lobe()
    common = dict(normal=lobe.a_priori_normal, friction=friction, seed=seed, stiffness=lobe.stiffness,
                  truth=lobe.true_height, compensate=False)
    return lobe, {p: shape_scan(lobe.surface, lobe.bounds, p, **common) for p in ("raster", "cycloid")}


def binned_residuals(result):
    """Mean residual (mm) of line points per slope bin, uphill (> 0) and downhill (< 0)."""
    res, slope = result.residuals(), result.slope_along_motion()
    on_line = result.samples["line"] == np.round(result.samples["line"])
    centres, means = [], []
    for lo, hi in SLOPE_BINS:
        for sign in (-1, 1):
            sel = on_line & (sign * slope >= lo) & (sign * slope < hi)
            if sel.any():
                centres.append(sign * 0.5 * (lo + hi))
                means.append(res[sel].mean() * MM)
    order = np.argsort(centres)
    return np.array(centres)[order], np.array(means)[order]


def figure(lobe, scans, path: Path) -> None:
    raster, cycloid = scans["raster"], scans["cycloid"]
    fig, ax = plt.subplots(2, 3, figsize=(16, 9.5))
    x, y, _ = cycloid.grid
    extent = (x[0] * MM, x[-1] * MM, y[0] * MM, y[-1] * MM)
    limit = max(abs(r.grid[2] - r.truth).max() for r in scans.values()) * MM
    cmap = plt.get_cmap("viridis")
    for a, r, title in ((ax[0, 0], cycloid, "(a) cycloid, filtered: Z - Z_true (Fig. 10)"),
                        (ax[0, 1], raster, "(b) raster, unfiltered: Z - Z_true")):
        im = a.imshow((r.grid[2] - r.truth) * MM, origin="lower", extent=extent, cmap=cmap, vmin=-limit, vmax=0.0)
        a.set_title(f"{title}\nmax {r.errors['max'] * MM:.2f}, RMS {r.errors['rms'] * MM:.2f}, "
                    f"offset-free max {r.errors['shape_max'] * MM:.2f} (mm)", fontsize=10)
        a.set_xlabel("x (mm)")
        a.set_ylabel("y (mm)")
        fig.colorbar(im, ax=a, label="error (mm)")
    window = raster.samples["line"] <= 2
    ax[0, 1].plot(raster.contact[window, 0] * MM, raster.contact[window, 1] * MM, "k-", lw=1.2,
                  label="raster path, lines 0-2")
    ax[0, 1].legend(loc="lower right", fontsize=8)

    a = ax[0, 2]
    colours = ("tab:blue", "tab:green", "tab:red")
    for colour, (dy, (xs, zc, zt)) in zip(colours, sorted(cycloid.errors["cross_sections"].items())):
        _, zr, _ = raster.errors["cross_sections"][dy]
        a.plot(xs * MM, zc * MM, "-", color=colour, label=f"cycloid, y = {dy * MM:+.0f} mm")
        a.plot(xs * MM, zr * MM, "--", color=colour, label=f"raster, y = {dy * MM:+.0f} mm")
        a.plot(xs[::4] * MM, zt[::4] * MM, "D", color=colour, ms=4, mfc="none", label=f"truth, y = {dy * MM:+.0f} mm")
    a.set_title("(c) cross-sections (Fig. 9b): solid cycloid, dashed raster, diamonds truth", fontsize=10)
    a.set_xlabel("x (mm)")
    a.set_ylabel("z (mm)")
    a.set_ylim(None, 1.5)
    a.legend(fontsize=7, ncol=3, loc="upper center")

    a = ax[1, 0]
    for r, style, name in ((raster, "o-", "raster"), (cycloid, "s-", "cycloid")):
        c, m = binned_residuals(r)
        a.plot(c, m, style, label=f"{name}: downhill - uphill {direction_asymmetry(r) * MM:.2f} mm")
    a.axvline(0.0, color="0.6", lw=0.8)
    a.set_title(f"(d) raw points: residual vs slope along the motion (Fig. 2), friction {raster.settings['friction']}",
                fontsize=10)
    a.set_xlabel("slope along the motion in the scan frame (-: downhill, +: uphill)")
    a.set_ylabel("mean point residual z - z_true (mm)")
    a.legend(fontsize=8)

    a = ax[1, 1]
    t = cycloid.samples["t"]
    sel = (t > t[0] + 60.0) & (t < t[0] + 75.0)
    a.plot(t[sel], cycloid.samples["normal_force"][sel], lw=0.8, label="normal force w . f (filtered)")
    a.plot(t[sel], cycloid.samples["motion_force"][sel], lw=0.8, label="|motion-space force| (filtered)")
    a.axhline(cycloid.settings["force"], color="k", lw=0.8, ls=":", label="setpoint 0.075 N")
    a.axhline(MOTION_FORCE_THRESHOLD, color="tab:red", lw=0.8, ls="--", label="filter threshold 0.02 N")
    a.set_title(f"(e) cycloid forces; {cycloid.kept.mean():.0%} of its points pass the filter", fontsize=10)
    a.set_xlabel("t (s)")
    a.set_ylabel("force (N)")
    a.legend(fontsize=8)

    a = ax[1, 2]
    lines = cycloid.samples["line"]
    part = (lines >= 4) & (lines <= 6)
    x0, x1, y0, y1 = (v * MM for v in lobe.bounds)
    a.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="0.5", lw=0.8)
    a.plot(cycloid.contact[part, 0] * MM, cycloid.contact[part, 1] * MM, lw=0.5,
           label="cycloid, lines 4-6 (contact points)")
    kept = part & cycloid.kept
    a.plot(cycloid.contact[kept, 0] * MM, cycloid.contact[kept, 1] * MM, ".", ms=0.6, color="tab:red",
           label="kept by the filter")
    part = (raster.samples["line"] >= 4) & (raster.samples["line"] <= 6)
    a.plot(raster.contact[part, 0] * MM, raster.contact[part, 1] * MM, "k-", lw=1.0, label="raster, lines 4-6")
    a.set_title("(f) paths in x-y (Fig. 3: a = 1/pi mm, b = 2 mm, 2 mm spacing)", fontsize=10)
    a.set_xlabel("x (mm)")
    a.set_ylabel("y (mm)")
    a.set_aspect("equal")
    a.set_ylim(-6.5, 9.0)
    a.legend(fontsize=7, loc="upper center", ncol=2, markerscale=10)
    force = raster.settings["force"]
    fig.suptitle(f"Kidney lobe shape scan: a-priori normal error mean {lobe.a_priori_error_mean_deg:.0f} deg, "
                 f"max {lobe.a_priori_error_max_deg:.0f} deg; {force} N on {KIDNEY_STIFFNESS:.0f} N/m tissue "
                 f"(deflection F/k = {force / KIDNEY_STIFFNESS * MM:.2f} mm)", fontsize=12)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(out_dir: Path | str = OUT, friction: float = 0.2, seed: int = 1, study: bool = False) -> dict:
    lobe, scans = scan_both(friction, seed)
    summary = {}
    for name, r in scans.items():
        e = r.errors
        summary[name] = e
        print(f"{name:8s} max {e['max'] * MM:.2f} mm  RMS {e['rms'] * MM:.2f} mm  mean {e['mean'] * MM:+.2f} mm  "
              f"offset-free max {e['shape_max'] * MM:.2f} mm  inner max {e['inner_max'] * MM:.2f} mm  "
              f"points kept {r.kept.mean():.0%}  "
              f"({r.simulated_time:.0f} s simulated in {r.wall_time:.1f} s)")
    reduction = 1 - summary["cycloid"]["max"] / summary["raster"]["max"]
    print(f"cycloid lowers the maximum error by {reduction:.1%} (paper: 7.5%; paper maximum < 2.5 mm)")
    path = Path(out_dir) / "shape_scan.png"
    figure(lobe, scans, path)
    print(f"figure: {path}")
    if study:
        rows = pattern_study(lobe.surface, lobe.bounds, normal=lobe.a_priori_normal, stiffness=lobe.stiffness,
                             truth=lobe.true_height)
        print("friction seed pattern  filtered  max   RMS   shape-max  kept  asymmetry (mm)")
        for row in rows:
            print(f"{row['friction']:.2f}     {row['seed']}   {row['pattern']:8s} {str(row['filtered']):5s}  "
                  f"{row['max'] * MM:.2f}  {row['rms'] * MM:.2f}  {row['shape_max'] * MM:.2f}       "
                  f"{row['kept']:.2f}  {row['asymmetry'] * MM:.2f}")
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--friction", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--study", action="store_true")
    args = parser.parse_args()
    main(args.out, args.friction, args.seed, args.study)
