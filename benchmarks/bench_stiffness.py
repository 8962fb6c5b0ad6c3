"""Stiffness exploration: palpation speed on the phantom, and the whole Fig. 11 study.

    python -m benchmarks.bench_stiffness [--quick] [--figures DIR]

Speed: one compiled palpation diagram (robot + tissue + sensor chain + position
filter + computed torque + state machine + ImpedanceEstimator, 5 kHz base tick)
palpates points of the 16 x 16 mm two-material phantom; each node only sets
parameters and resets. Reported: palpations per second of wall-clock time,
simulated seconds per palpation, the real-time factor, and the compile (or
disk-cache load) time, for the specialized and the shared table loop.

Accuracy: K_zz against the phantom's map at nodes more than 0.5 mm from the
material boundary; statuses.

Fig. 11: kernel search (palpated, criterion K_nn; fast path on the phantom's
tensor map, criterion V of Eq. 18) against the full raster at step_min, for
several (step_min, step_max); R_s; segmentation (symmetric-difference area,
misclassified nodes) by nearest node and by linear interpolation; the wall time
of each run; and an eps sweep showing how R_s rises as eps approaches the
estimate's noise.

Prints markdown and writes it to ``benchmarks/results/stiffness.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from palpate.diagrams.exploration.kernel import stiffness_volume
from palpate.diagrams.exploration.palpation import Palpator
from palpate.diagrams.exploration.stiffness_map import (
    MM,
    phantom_tissue,
    plot_fig11,
    run_stiffness_map,
)
from palpate.plants.phantoms import stiffness_phantom

HERE = Path(__file__).resolve().parent


def speed(ph, n_nodes: int, specialize: bool):
    started = time.perf_counter()
    pal = Palpator(phantom_tissue(ph), specialize=specialize)
    build = time.perf_counter() - started
    rng = np.random.default_rng(1)
    pts = rng.uniform(0.5 * MM, 15.5 * MM, size=(n_nodes, 2))
    pal.palpate(np.array([8 * MM, 2 * MM, 0.0]), [0, 0, 1])  # warm-up
    results, t0 = [], time.perf_counter()
    for x, y in pts:
        results.append(pal.palpate(np.array([x, y, 0.0]), [0.0, 0.0, 1.0]))
    wall = time.perf_counter() - t0
    sim = sum(r.duration for r in results)
    return pal, build, wall, sim, pts, results


def accuracy(ph, pts, results):
    from palpate.diagrams.exploration.stiffness_map import _distance_to_boundary

    far = _distance_to_boundary(ph, pts[:, 0], pts[:, 1]) > 0.5 * MM
    truth = np.array([float(ph.stiffness.along(x, y)) for x, y in pts])
    kzz = np.array([r.K[2, 2] for r in results])
    err = np.abs(kzz - truth) / truth
    statuses = {}
    for r in results:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    excite = np.array([r.phases["retract"] - r.phases["excite"] for r in results if "excite" in r.phases])
    tangential = np.array([np.abs(r.K_local[:2, :2]).max() for r in results])
    return dict(err_mean=float(err[far].mean()), err_max=float(err[far].max()), n_far=int(far.sum()),
                statuses=statuses, excite_mean=float(excite.mean()), excite_max=float(excite.max()),
                tangential_median=float(np.median(tangential)), n=len(results))


def seg_cells(run):
    a, b = run.segmentations["nearest"], run.segmentations["linear"]
    return (f"{a.symmetric_difference_area / MM**2:.2f} ({100 * a.symmetric_difference_fraction:.1f} %) | "
            f"{b.symmetric_difference_area / MM**2:.2f} ({100 * b.symmetric_difference_fraction:.1f} %) | "
            f"{100 * a.node_misclassification:.1f} % | {100 * b.grid_misclassification:.1f} %")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer nodes and configurations")
    ap.add_argument("--figures", type=Path, default=None, help="write Fig. 11 PNGs into this directory")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "stiffness.md")
    args = ap.parse_args(argv)
    ph = stiffness_phantom()
    ph_t = stiffness_phantom(tensor=True)
    contrast = ph.hard_stiffness - ph.soft_stiffness
    eps_k = 0.5 * contrast
    v_hard = stiffness_volume(np.diag([2 / 3, 2 / 3, 1.0]) * ph.hard_stiffness)
    v_soft = stiffness_volume(np.diag([2 / 3, 2 / 3, 1.0]) * ph.soft_stiffness)
    eps_v = 0.5 * (v_hard - v_soft)
    n_nodes = 20 if args.quick else 60

    lines = [
        "## Stiffness exploration: palpation and kernel search (issue 6; paper Sec. 4.3.2, 5.2, Figs. 4-6, 11)",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the start (wall times scale with it), Python {platform.python_version()}; "
        f"`python -m benchmarks.bench_stiffness{' --quick' if args.quick else ''}`. Phantom: 16 x 16 mm, "
        f"k_hard = {ph.hard_stiffness:.0f} N/m (Shore A 41), k_soft = {ph.soft_stiffness:.0f} N/m (Shore A 27), "
        f"flat, Kelvin-Voigt, friction 0.1; sensor Nano17-class (1/160 N noise and quantization) through the "
        f"paper's chain; paper excitation 0.1 mm p-p at 0.8 / 0.9 / 1.0 Hz on u / v / w.",
        "",
        "### Palpation speed (one compiled diagram, set_param + reset per node)",
        "",
        "| loop | build + compile or cache load [s] | palpations / wall s | simulated s / palpation | "
        "wall ms / palpation | x real time |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    pal = None
    acc = None
    for specialize in (True, False):
        p, build, wall, sim, pts, results = speed(ph, n_nodes, specialize)
        name = "`compile(specialize=True)` (default)" if specialize else "shared table loop"
        lines.append(f"| {name} | {build:.2f} | {n_nodes / wall:.1f} | {sim / n_nodes:.2f} | "
                     f"{1e3 * wall / n_nodes:.1f} | {sim / wall:.0f} |")
        if specialize:
            pal, acc = p, accuracy(ph, pts, results)
    st = ", ".join(f"{k}: {v}" for k, v in sorted(acc["statuses"].items()))
    lines += [
        "",
        f"{n_nodes} random points over the phantom (wall time excludes the build). Accuracy of K_zz against the "
        f"map at the {acc['n_far']} points farther than 0.5 mm from the boundary: mean {100 * acc['err_mean']:.2f} %, "
        f"max {100 * acc['err_max']:.2f} %. Statuses: {st} (no convergence happens on the boundary itself, where "
        f"k_n changes under the probe's tangential excitation; the estimate at the 4 s limit is still reported). "
        f"Excitation lasted {acc['excite_mean']:.2f} s on average (max {acc['excite_max']:.1f} s). Tangential "
        f"stiffness estimates: median largest |K_uv| entry {acc['tangential_median']:.0f} N/m -- the plant has no "
        f"tangential elasticity (friction only), so V = s1 s2 s3 of an estimate is not a material property here.",
        "",
        "### Fig. 11: kernel search against the full raster",
        "",
        f"eps = half the contrast: {eps_k:.0f} N/m for K_nn; {eps_v:.3g} (N/m)^3 = {eps_v * 1e-9:.3g} N^3/mm^3 for V "
        f"(the paper's 90 N^3/mm^3 belongs to its stiffer phantom and would never trigger here). Segmentation: "
        f"two-means threshold; sym. diff. = area between estimated and true hard region [mm^2] (share of the true "
        f"hard area, {ph.hard_area / MM**2:.0f} mm^2); node misclass. = explored nodes on the wrong side; grid "
        f"misclass. = full-resolution nodes on the wrong side after linear interpolation.",
        "",
        "| step_max -> step_min [mm] | run | nodes | R_s | sym. diff. nearest | sym. diff. linear | node misclass. | "
        "grid misclass. | simulated [s] | wall [s] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    configs = [(4.0, 2.0), (4.0, 1.0)] if args.quick else [(4.0, 2.0), (4.0, 1.0), (8.0, 1.0), (4.0, 0.5)]
    fig_runs = {}
    totals = []
    for smax, smin in configs:
        t_cfg = time.perf_counter()
        runs = [
            run_stiffness_map(ph, smin * MM, smax * MM, eps_k, "physical", "K_nn", palpator=pal,
                              label="kernel search, palpated, K_nn"),
            run_stiffness_map(ph, smin * MM, smin * MM, eps_k, "physical", "K_nn", palpator=pal,
                              label="full raster, palpated, K_nn"),
            run_stiffness_map(ph_t, smin * MM, smax * MM, eps_v, "function", "V", label="kernel search, fast path, V"),
            run_stiffness_map(ph_t, smin * MM, smin * MM, eps_v, "function", "V", label="full raster, fast path, V"),
        ]
        if (smax, smin) == (4.0, 1.0):
            runs.append(run_stiffness_map(ph, smin * MM, smax * MM, eps_v, "physical", "V", palpator=pal,
                                          label="kernel search, palpated, V (degenerate)"))
        totals.append(((smax, smin), time.perf_counter() - t_cfg, runs[0].wall_time + runs[1].wall_time))
        for run in runs:
            r = run.result
            lines.append(f"| {smax:g} -> {smin:g} | {run.label} | {r.n_nodes} | {100 * r.ratio_searched:.1f} % | "
                         f"{seg_cells(run)} | {r.simulated_time:.0f} | {run.wall_time:.2f} |")
        fig_runs[(smax, smin)] = runs
    lines += [
        "",
        "Whole Fig. 11 study per configuration (the runs above, segmentations included): " + "; ".join(
            f"{a:g} -> {b:g} mm: {t:.1f} s ({p:.1f} s of it palpated kernel search + raster)" for (a, b), t, p in totals)
        + ".",
        "",
    ]

    # eps sweep on the palpated kernel search
    smax, smin = 4.0, 1.0
    lines += [
        f"### R_s against eps (palpated, {smax:g} -> {smin:g} mm, criterion K_nn)",
        "",
        "| eps / contrast | eps [N/m] | nodes | R_s | sym. diff. linear [mm^2] | wall [s] |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for frac in ([0.02, 0.5] if args.quick else [0.005, 0.01, 0.02, 0.05, 0.25, 0.5, 0.9]):
        run = run_stiffness_map(ph, smin * MM, smax * MM, frac * contrast, "physical", "K_nn", palpator=pal)
        lines.append(f"| {frac:g} | {frac * contrast:.0f} | {run.n_nodes} | {100 * run.result.ratio_searched:.1f} % | "
                     f"{run.segmentations['linear'].symmetric_difference_area / MM**2:.2f} | {run.wall_time:.2f} |")
    lines += [
        "",
        "Between the materials only pairs across the boundary exceed a threshold above the estimate's noise, so R_s "
        "is set by the boundary's length and the number of levels (36 % at 4 -> 1 mm); R_s approaches the paper's "
        "85 % only when eps comes down to the node-to-node scatter of the estimates (about 1 % of k), where noise "
        "triggers kernels everywhere.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
        for (a, b), runs in fig_runs.items():
            plot_fig11(runs[0], ph, args.figures / f"fig11_palpated_{a:g}_{b:g}.png")
            plot_fig11(runs[2], ph_t, args.figures / f"fig11_fastpath_V_{a:g}_{b:g}.png")


if __name__ == "__main__":
    main()
