"""Following a cleft (paper Algorithm 2, Sec. 5.3, Figs. 12, 13): accuracy, failure boundary, speed.

    python -m benchmarks.bench_cleft [--quick]

Writes benchmarks/results/cleft.md. Every physical row is one run of the compiled
follower (palpate.diagrams.exploration.cleft.CleftFollower): robot under computed
torque, the plants.Tissue with the cleft (and the foam's stress relaxation),
the force sensor and the paper's filter chain, the impedance RLS fed by the
paper's excitation (0.1 mm p-p, 0.8 / 0.9 / 1.0 Hz, 5 s per node), the SVD of
K, predictor and corrector, all in one loop. Geometric-model rows use
follow_cleft_model (exact K and wall force, quasi-static) with the same rules.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np

from palpate.diagrams.exploration.cleft import (
    CleftFollower,
    CleftSettings,
    follow_cleft_model,
    phantom_start,
    phantom_tissue,
)
from palpate.diagrams.exploration.sensing import predicted_noise_std, raw_noise_for
from palpate.plants.cleft import Cleft
from palpate.plants.phantoms import FISSURE_CONTROL_POINTS_MM, KIDNEY_STIFFNESS, foam_cleft, kidney_fissure
from palpate.plants.tissue import Tissue

HERE = Path(__file__).resolve().parent
MM = 1e-3


def mm(v, digits=3):
    return "-" if v is None or not np.isfinite(v) else f"{1e3 * v:.{digits}f}"


def foam_case(amplitude, wavelength, length, seeds, settings=None, specialize=False):
    foam = foam_cleft(amplitude=amplitude, wavelength=wavelength, length=length)
    t0 = time.perf_counter()
    follower = CleftFollower(phantom_tissue(foam, friction=0.1), settings, specialize=specialize)
    compile_s = time.perf_counter() - t0
    start, heading = phantom_start(foam, depth=2 * MM)
    runs = [follower.run(start, heading, foam.cleft.length - 1.5 * MM, seed=s) for s in seeds]
    return foam, runs, compile_s


def dense_corner(angle_deg, leg=8 * MM, spacing=0.05 * MM):
    a = np.radians(angle_deg)
    u = np.linspace(0.0, leg, int(round(leg / spacing)) + 1)
    pts = np.r_[np.c_[u, np.zeros_like(u)], np.c_[leg + u[1:] * np.cos(a), u[1:] * np.sin(a)]]
    return Cleft(pts, width=2 * MM, wall_stiffness=150.0, along_stiffness=15.0, depth_stiffness=150.0)


def sticky_kidney(kidney, mu_sticky, mu_wet=0.05):
    """The kidney fissure's tissue with its walls' friction ``mu_sticky`` for 8 <= x <= 10 mm (``mu_wet`` elsewhere)."""
    def friction(x, y):
        return np.where((x >= 8 * MM) & (x <= 10 * MM), mu_sticky, mu_wet)

    cleft = Cleft(FISSURE_CONTROL_POINTS_MM * MM, width=1.5 * MM, wall_stiffness=KIDNEY_STIFFNESS, friction=friction,
                  spline=True, samples=321)
    return Tissue(kidney.surface, kidney.stiffness, friction=0.1, clefts=[cleft])


def covered(cleft, r):
    if not r.followed.any():
        return 0.0
    s = cleft.closest(r.path[r.followed, :2]).arclength
    return float((s.max() - s[0]) / (cleft.length - s[0]))


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    quick = "--quick" in args
    seeds = [0, 1] if quick else [0, 1, 2, 3, 4]
    lines = [
        "## Cleft following: Algorithm 2 (issue 7; paper Sec. 4.4, 5.3, Figs. 12, 13)",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numba {numba.__version__}; `python -m benchmarks.bench_cleft`. Defaults: mu_p = 1 mm, mu_c = 0.25 mm "
        "(halved at each force reversal), eps_f = 0.01 N, at most 12 corrector steps, motion in the plane z = const; "
        "per node 0.3 s settle + 5 s excitation (the paper's 0.1 mm p-p at 0.8 / 0.9 / 1.0 Hz on x / y / z, "
        "orthogonal over 5 s) + moves at 5 mm/s with 0.06 s holds; Nano17-class sensor (1/160 N noise and "
        f"quantization, {1e3 * float(np.max(predicted_noise_std())):.2f} mN after the paper's chain). "
        "Errors are distances of the nodes to the true curve over the nodes whose palpation passed the cleft test.",
        "",
    ]

    # -- Fig. 12: the foam phantom ------------------------------------------------------------------------------------
    t0 = time.perf_counter()
    foam, runs, compile_s = foam_case(5 * MM, 40 * MM, 40 * MM, seeds)
    k_wall = foam.equilibrium_stiffness
    lines += [
        "### Fig. 12: foam phantom, sinusoidal cut (amplitude 5 mm, wavelength 40 mm, length 40 mm, 45.6 mm of arc)",
        "",
        "Foam: 150 N/m relaxed, 220 N/m instantaneous, tau 0.5 s (stress relaxation on), friction 0.1, seam 2 mm "
        f"wide, probe 2 mm deep. Corrector tolerance eps_f / k_wall = {1e3 * 0.01 / k_wall:.3f} mm. "
        "The paper: error under 1.5 mm everywhere along the feature.",
        "",
        "| sensor seed | nodes | reason | max error [mm] | rms error [mm] | max before correction [mm] | "
        "corrector steps | simulated [s] | wall [s] |",
        "|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for s, r in zip(seeds, runs):
        lines.append(f"| {s} | {r.n_nodes} | {r.reason} | {mm(r.max_error)} | {mm(r.rms_error)} | "
                     f"{mm(np.nanmax(r.predicted_error))} | {r.total_corrections} | {r.duration:.0f} | "
                     f"{r.wall_time:.2f} |")
    mx = max(r.max_error for r in runs)
    rms = float(np.sqrt(np.mean(np.concatenate([r.error[r.followed] ** 2 for r in runs]))))
    per_node = np.mean([r.wall_time / r.n_nodes for r in runs])
    sim_per_node = np.mean([r.duration / r.n_nodes for r in runs])
    lines += ["", f"Over {len(seeds)} seeds: max {mm(mx)} mm, rms {mm(rms)} mm (paper: < 1.5 mm). "
              f"{sim_per_node:.2f} s simulated and {1e3 * per_node:.0f} ms wall per node "
              f"({sim_per_node / per_node:.0f}x real time); diagram build + compile from the disk cache "
              f"{compile_s:.2f} s.", ""]
    print("fig 12 done", time.perf_counter() - t0)

    # -- amplitude and wavelength ------------------------------------------------------------------------------
    lines += [
        "### Cleft amplitude and wavelength (one period of the sine; physical loop)",
        "",
        "R_min = wavelength^2 / (4 pi^2 amplitude) is the sine's smallest radius of curvature; the sagitta "
        "mu_p^2 / (2 R_min) bounds how far a predictor step leaves the curve before correction.",
        "",
        "| amplitude [mm] | wavelength [mm] | R_min [mm] | sagitta [mm] | seeds | reasons | max error [mm] | "
        "rms error [mm] | max before correction [mm] | corrector steps / node |",
        "|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    cases = [(2.5, 20), (5, 20), (7.5, 20), (2.5, 40), (7.5, 40), (10, 40)]
    if quick:
        cases = cases[:2]
    for A, lam in cases:
        _, rr, _ = foam_case(A * MM, lam * MM, lam * MM, seeds[:2])
        R = (lam * MM) ** 2 / (4 * np.pi ** 2 * A * MM)
        mx = max(r.max_error for r in rr)
        rms = float(np.sqrt(np.mean(np.concatenate([r.error[r.followed] ** 2 for r in rr]))))
        pe = max(np.nanmax(r.predicted_error) for r in rr)
        cps = np.mean([r.total_corrections / r.n_nodes for r in rr])
        reasons = ", ".join(sorted({r.reason for r in rr}))
        lines.append(f"| {A:g} | {lam:g} | {1e3 * R:.2f} | {1e3 * (1 * MM) ** 2 / (2 * R):.3f} | {len(rr)} | "
                     f"{reasons} | {mm(mx)} | {mm(rms)} | {mm(pe)} | {cps:.2f} |")
    lines.append("")
    print("sweep done", time.perf_counter() - t0)

    # -- the paper's noise level ---------------------------------------------------------------------------------------
    lines += [
        "### The paper's force noise (0.01 N after the chain instead of 0.5 mN)",
        "",
        "The excitation's force amplitude on the foam is k A = 150 N/m x 0.05 mm = 7.5 mN, below this noise. "
        "eps_f = 0.03 N (3 sigma); one re-palpation at a node that fails the cleft test (the default).",
        "",
        "| excitation per node [s] | seeds | reasons | share of the cut followed (min) | max error [mm] | "
        "rms error [mm] | corrector steps / node | median sigma_least / sigma_wall |",
        "|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for T, n_seeds in ((5.0, 3), (10.0, 3), (20.0, 2)):
        if quick and T > 5:
            continue
        noisy = replace(CleftSettings().palpation, excite_min=T, excite_max=T,
                        sensor_noise=float(np.max(raw_noise_for(0.01))))
        f, rr, _ = foam_case(5 * MM, 40 * MM, 40 * MM, seeds[:n_seeds], CleftSettings(eps_f=0.03, palpation=noisy))
        mx = max(r.max_error for r in rr)
        rms = float(np.sqrt(np.mean(np.concatenate([r.error[r.followed] ** 2 for r in rr]))))
        cps = np.mean([r.total_corrections / r.n_nodes for r in rr])
        an = np.median(np.concatenate([r.singular_values[r.followed, 2] / r.singular_values[r.followed, 1]
                                       for r in rr]))
        share = min(covered(f.cleft, r) for r in rr)
        lines.append(f"| {T:g} | {len(rr)} | {', '.join(sorted({r.reason for r in rr}))} | {100 * share:.0f} % | "
                     f"{mm(mx)} | {mm(rms)} | {cps:.2f} | {an:.3f} |")
    lines += ["", "Loosening the cleft test instead (anisotropy_max 0.7, 5 s) lets a wrong estimate pass: one of three "
              "seeds then wandered 3 mm off the cut before it was lost; the default 0.5 is kept.", ""]
    print("noise done", time.perf_counter() - t0)

    # -- failure boundary ---------------------------------------------------------------------------------------------
    lines += [
        "### Failure boundary",
        "",
        "Geometric model (exact K and wall forces), sines of wavelength 10 mm with growing amplitude, whole period:",
        "",
        "| mu_p [mm] | R_min [mm] | reason | max node error [mm] | max before correction [mm] | "
        "bound eps_f/k + mu_p^2/2R [mm] |",
        "|---:|---:|---|---:|---:|---:|",
    ]
    for mu_p in (0.5 * MM, 1 * MM, 2 * MM):
        for A in (0.5, 2.5, 8.0):
            f = foam_cleft(amplitude=A * MM, wavelength=10 * MM, length=10 * MM)
            r = follow_cleft_model(f.cleft, [0, 0, -2 * MM], [1, 0, 0], f.cleft.length - 1.5 * MM, mu_p=mu_p)
            R = (10 * MM) ** 2 / (4 * np.pi ** 2 * A * MM)
            lines.append(f"| {1e3 * mu_p:g} | {1e3 * R:.2f} | {r.reason} | {mm(r.max_error)} | "
                         f"{mm(np.nanmax(r.predicted_error))} | {mm(0.01 / 150 + mu_p ** 2 / (2 * R))} |")
    lines += ["", "Corners (two 8 mm legs, dense vertices), share of the cleft followed, geometric model:", "",
              "| mu_p [mm] | " + " | ".join(f"{a} deg" for a in (45, 90, 97.5, 120, 150, 172.5)) + " |",
              "|---:|" + "---:|" * 6]
    for mu_p in (0.5 * MM, 1 * MM, 2 * MM):
        row = []
        for a in (45, 90, 97.5, 120, 150, 172.5):
            c = dense_corner(a)
            r = follow_cleft_model(c, [1 * MM, 0, -1.5 * MM], [1, 0, 0], c.length - 1.5 * MM, mu_p=mu_p)
            row.append(f"{100 * covered(c, r):.0f} %")
        lines.append(f"| {1e3 * mu_p:g} | " + " | ".join(row) + " |")
    lines += ["", "Physical loop on the same shapes (flat foam-like tissue, 150 N/m walls, friction 0.1):", "",
              "| shape | mu_p [mm] | reason | share followed | max error [mm] | nodes |", "|---|---:|---|---:|---:|---:|"]
    from palpate.plants.fields import HeightMap, StiffnessMap
    from palpate.plants.tissue import Tissue

    def flat_tissue(cleft):
        gx = np.linspace(-6 * MM, 26 * MM, 65)
        gy = np.linspace(-6 * MM, 14 * MM, 41)
        return Tissue(HeightMap(gx, gy, np.zeros((gy.size, gx.size))), StiffnessMap.uniform(gx, gy, 150.0),
                      friction=0.1, clefts=[cleft])

    # start 1 mm in: the 1 mm steps put a node on the corner vertex; 1.5 mm: nodes straddle it
    shapes = [(f"corner {a} deg, start {s0:g} mm", dense_corner(a), 1 * MM, s0)
              for a in (45, 60, 75, 90, 150) for s0 in (1.0, 1.5)] + [("corner 120 deg", dense_corner(120), 2 * MM, 1.0)]
    if quick:
        shapes = shapes[:2]
    for name, c, mu_p, s0 in shapes:
        fol = CleftFollower(flat_tissue(c), CleftSettings(mu_p=mu_p))
        r = fol.run([s0 * MM, 0, -1.5 * MM], [1, 0, 0], c.length - s0 * MM - 0.5 * MM, seed=0)
        lines.append(f"| {name} | {1e3 * mu_p:g} | {r.reason} | {100 * covered(c, r):.0f} % | {mm(r.max_error)} | "
                     f"{r.n_nodes} |")
    for A in ((2.5,) if quick else (2.5, 8.0)):
        f = foam_cleft(amplitude=A * MM, wavelength=10 * MM, length=10 * MM)
        fol = CleftFollower(phantom_tissue(f, friction=0.1))
        start, heading = phantom_start(f, 2 * MM)
        r = fol.run(start, heading, f.cleft.length - 1.5 * MM, seed=0)
        R = (10 * MM) ** 2 / (4 * np.pi ** 2 * A * MM)
        lines.append(f"| sine 10 mm, amplitude {A:g} mm (R_min {1e3 * R:.2f} mm) | 1 | {r.reason} | "
                     f"{100 * covered(f.cleft, r):.0f} % | {mm(r.max_error)} | {r.n_nodes} |")
    # end of the cleft and a start outside it
    f = foam_cleft(amplitude=5 * MM, wavelength=40 * MM, length=20 * MM)
    fol = CleftFollower(phantom_tissue(f, friction=0.1))
    start, heading = phantom_start(f, 2 * MM)
    r = fol.run(start, heading, 40 * MM, seed=0)
    end = f.cleft.points[-1]
    last_valid = r.path[r.followed][-1]
    past = float((last_valid[:2] - end) @ f.cleft.tangents[-1])
    lines += ["", f"End of the cleft (physical, foam cut 20 mm long, asked for 40 mm): reason {r.reason} after "
              f"{r.n_nodes} nodes; the last node that passed the cleft test is {mm(past, 2)} mm past the end "
              f"along the tangent, the final node {mm(float((r.path[-1, :2] - end) @ f.cleft.tangents[-1]), 2)} mm "
              f"past it; {int(r.cycling.sum())} node(s) flagged cycling at the soft end cap.", ""]
    out = fol.run(np.r_[10 * MM, 8 * MM, -2 * MM], [1, 0, 0], 10 * MM, seed=0)
    lines += [f"Start 8 mm beside the cut: reason {out.reason} after {out.n_nodes} node "
              f"({out.duration:.1f} s simulated: insertion, relax, a palpation and its one repetition); in-plane "
              f"sigma_wall / "
              f"sigma_normal = {out.singular_values[0, 1] / out.singular_values[0, 0]:.3f} "
              f"(a cleft needs >= 0.3).", ""]
    print("boundary done", time.perf_counter() - t0)

    # -- Fig. 13: kidney fissure with friction -------------------------------------------------------------------------
    tk = time.perf_counter()
    kidney = kidney_fissure(spacing=0.05 * MM)
    build = time.perf_counter() - tk
    start, heading = phantom_start(kidney, 1 * MM)
    lines += [
        "### Fig. 13: kidney-like fissure with friction (tissue sticks to the probe for 8 <= x <= 10 mm)",
        "",
        f"Fissure 32.5 mm long, 1.5 mm wide, 40 N/m, in a grooved dome (surface grid 0.05 mm; built in {build:.0f} s), "
        "probe 1 mm below the surface at the start, eps_f = 0.02 N (the dome's slope puts about 0.01 N of normal "
        "force into the plane of motion). The walls' friction is 0.05 outside 8-10 mm and the row's value inside "
        "(the phantom's own: 0.3); they stick with their shear stiffness up to mu N, then slide. Time limit 300 s "
        "simulated.",
        "",
        "| walls' mu in 8-10 mm | remedy | reason | nodes | cycling nodes | nodes with 8 <= x <= 10.5 mm | "
        "progress [mm] | max error [mm] | simulated [s] |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for mu in (0.05, 0.3, 0.5):
        fol = CleftFollower(sticky_kidney(kidney, mu), CleftSettings(eps_f=0.02))
        for remedy in (False, True):
            if mu == 0.05 and not remedy:
                continue
            fol.set(remedy=remedy)
            r = fol.run(start, heading, 31 * MM, seed=1, max_duration=300.0)
            inside = int(np.sum((r.path[:, 0] >= 8 * MM) & (r.path[:, 0] <= 10.5 * MM)))
            lines.append(f"| {mu:g} | {'on' if remedy else 'off'} | {r.reason} | {r.n_nodes} | {int(r.cycling.sum())} | "
                         f"{inside} | {1e3 * r.travelled:.1f} | {mm(r.max_error)} | {r.duration:.0f} |")
    lines.append("")
    print("fig 13 done", time.perf_counter() - t0)

    # -- speed ---------------------------------------------------------------------------------------------------------
    _, spec, spec_compile = foam_case(5 * MM, 40 * MM, 40 * MM, [0], specialize=True)
    t1 = time.perf_counter()
    model = [follow_cleft_model(foam.cleft, [0, 0, -2 * MM], [1, 0, 0], foam.cleft.length - 1.5 * MM)
             for _ in range(5)]
    model_s = (time.perf_counter() - t1) / 5
    r0 = runs[0]
    lines += [
        "### Speed",
        "",
        "| loop | build + compile (disk cache) [s] | wall per node [ms] | simulated per node [s] | x real time |",
        "|---|---:|---:|---:|---:|",
        f"| shared table loop (default) | {compile_s:.2f} | {1e3 * r0.wall_time / r0.n_nodes:.0f} | "
        f"{r0.duration / r0.n_nodes:.2f} | {r0.duration / r0.wall_time:.0f} |",
        f"| `specialize=True` | {spec_compile:.2f} | {1e3 * spec[0].wall_time / spec[0].n_nodes:.0f} | "
        f"{spec[0].duration / spec[0].n_nodes:.2f} | {spec[0].duration / spec[0].wall_time:.0f} |",
        "",
        f"The geometric model follows the same 45.6 mm cut in {1e3 * model_s:.0f} ms ({model[0].n_nodes} nodes). "
        "A cold compile of the follower's loop (15 block kinds, empty caches) takes about 60 s once per machine.",
        "",
    ]
    out_md = HERE / "results" / "cleft.md"
    out_md.parent.mkdir(exist_ok=True)
    tmp = out_md.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out_md)
    print("\n".join(lines))
    print(f"wrote {out_md} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
