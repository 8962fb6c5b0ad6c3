"""Shape scanning of the kidney lobe: cost of the full experiment, and raster against cycloid.

    python -m benchmarks.bench_shape [--quick]

Cost: the full 20 x 20 mm scan of ``palpate.plants.phantoms.kidney_lobe()`` (2 mm
spacing, 0.075 N, 2 mm/s, a = 1/pi mm, b = 2 mm), each pattern as one
diagram on a 0.2 ms tick (robot, tissue and sensor at 5 kHz, controller and
path at 1 kHz) compiled with ``specialize=True``: compile (or cache load),
run wall time, simulated time, real-time factor, base ticks per second, and
memory (tracemalloc peak of the whole ``shape_scan`` call, logging and fit
included; the process's peak RSS).

Accuracy (the Fig. 9/10 comparison): both patterns over friction 0.02-0.3 and
noise seeds, each fitted with and without the motion-space force filter
(``palpate.diagrams.exploration.pattern_study``); the paper pairs the unfiltered raster
with the filtered cycloid. Also: sensitivity to tissue stiffness and force noise.

Prints a markdown section and writes it to ``benchmarks/results/shape.md``.
"""

from __future__ import annotations

import argparse
import platform
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np

from palpate.diagrams.exploration import direction_asymmetry, pattern_study, shape_scan
from palpate.plants.phantoms import KIDNEY_STIFFNESS, kidney_lobe

HERE = Path(__file__).resolve().parent
MM = 1e3
VARIANTS = (("raster", False), ("cycloid", True), ("cycloid", False), ("raster", True))


def cost(lobe) -> list[str]:
    rows = ["| pattern | simulated (s) | base ticks | compile (s) | run (s) | real-time factor | ticks/s | "
            "whole call (s) | tracemalloc peak (MB) | contact points (kept) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    args = dict(normal=lobe.a_priori_normal, friction=0.2, seed=1, stiffness=lobe.stiffness, truth=lobe.true_height,
                compensate=False)
    for pattern in ("cycloid", "raster"):
        t0 = time.perf_counter()
        r = shape_scan(lobe.surface, lobe.bounds, pattern, **args)
        total = time.perf_counter() - t0
        tracemalloc.start()
        shape_scan(lobe.surface, lobe.bounds, pattern, **args)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        ticks = int(round(r.simulated_time / 2e-4))
        rows.append(f"| {pattern} | {r.simulated_time:.0f} | {ticks:,} | {r.compile_time:.2f} | {r.wall_time:.2f} | "
                    f"{r.real_time_factor:.0f} | {ticks / r.wall_time:,.0f} | {total:.1f} | {peak / 1e6:.0f} | "
                    f"{r.contact.shape[0]:,} ({r.kept.mean():.0%}) |")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows += ["", "compile: the diagram's compile in this process (kernels and loop from the disk cache after the first "
             "process); run: the compiled loop; whole call: shape_scan including logging, point selection and the "
             "gridfit solve. Memory from a second, traced call (the 1 kHz log of 12 signals is 8 bytes x 12 x "
             "simulated ms: 70 MB for the cycloid).",
             f"Process peak RSS after the four scans: {rss:.0f} MB (numba, the compiled loops and the results "
             "included)."]
    return rows


def _stats(values):
    a = np.asarray(values) * MM
    return f"{a.mean():.2f} ({a.min():.2f}-{a.max():.2f})"


def accuracy(lobe, frictions, seeds) -> list[str]:
    t0 = time.perf_counter()
    rows = pattern_study(lobe.surface, lobe.bounds, frictions=frictions, seeds=seeds, normal=lobe.a_priori_normal,
                         stiffness=lobe.stiffness, truth=lobe.true_height, compensate=False)
    wall = time.perf_counter() - t0
    out = [f"{len(frictions)} friction coefficients x {len(seeds)} seeds x 2 patterns, {wall:.0f} s. "
           "Errors in mm over the 41 x 41 grid nodes of the 20 x 20 mm area: mean over seeds (min-max). "
           "max = max |Z - Z_true|; offset-free = max |E - mean E| (the uniform deflection removed); "
           "inner = max over the nodes >= 1 mm inside the area; kept = fraction of contact points the filter "
           "keeps.", "",
           "| friction | variant | max | RMS | mean | offset-free max | inner max | kept |",
           "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for mu in frictions:
        for pattern, filtered in VARIANTS:
            sel = [r for r in rows if r["friction"] == mu and r["pattern"] == pattern and r["filtered"] == filtered]
            name = f"{pattern} {'filtered' if filtered else 'unfiltered'}" + (" (paper)" if sel[0]["paper"] else "")
            out.append(f"| {mu} | {name} | {_stats([r['max'] for r in sel])} | {_stats([r['rms'] for r in sel])} | "
                       f"{_stats([r['mean'] for r in sel])} | {_stats([r['shape_max'] for r in sel])} | "
                       f"{_stats([r['inner_max'] for r in sel])} | {np.mean([r['kept'] for r in sel]):.2f} |")
    out += ["", "Reduction of the maximum error by the cycloid (mean over seeds; the paper: 7.5 %):", "",
            "| friction | paper pairing: raster unfiltered -> cycloid filtered | pattern alone (both unfiltered) | "
            "filter alone (raster unfiltered -> filtered) | raster downhill - uphill residual (mm) | "
            "cycloid downhill - uphill (mm) |", "|---:|---:|---:|---:|---:|---:|"]
    for mu in frictions:
        def mean_of(pattern, filtered, key="max"):
            return np.mean([r[key] for r in rows if r["friction"] == mu and r["pattern"] == pattern
                            and r["filtered"] == filtered])
        paper = 1 - mean_of("cycloid", True) / mean_of("raster", False)
        pattern_only = 1 - mean_of("cycloid", False) / mean_of("raster", False)
        filter_only = 1 - mean_of("raster", True) / mean_of("raster", False)
        out.append(f"| {mu} | {paper:.1%} | {pattern_only:.1%} | {filter_only:.1%} | "
                   f"{mean_of('raster', False, 'asymmetry') * MM:.2f} | "
                   f"{mean_of('cycloid', False, 'asymmetry') * MM:.2f} |")
    return out


def per_line(lobe) -> list[str]:
    r = shape_scan(lobe.surface, lobe.bounds, "raster", normal=lobe.a_priori_normal, friction=0.3, seed=1,
                   stiffness=lobe.stiffness, truth=lobe.true_height, compensate=False)
    out = ["Raster, friction 0.3: mean residual z - z_true (mm) of each line's points sliding uphill and downhill "
           "(|slope along the motion| > 0.1 in the scan frame; Fig. 2). Even lines run +x, odd lines -x.", "",
           "| line | uphill | downhill | downhill - uphill |", "|---:|---:|---:|---:|"]
    for j, (up, down, _, _) in r.direction_bias(surface_normal=lobe.true_normal).items():
        out.append(f"| {j} | {up * MM:.2f} | {down * MM:.2f} | {(down - up) * MM:.2f} |")
    out.append(f"\nMatched-slope asymmetry over the whole scan: {direction_asymmetry(r) * MM:.2f} mm.")
    return out


def sensitivity(lobe) -> list[str]:
    out = ["Friction 0.2, seed 1; the paper's pairing (raster unfiltered, cycloid filtered). Errors in mm.", "",
           "| condition | raster max | raster RMS | cycloid max | cycloid RMS | reduction of max | cycloid kept |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for name, kw in ((f"kidney_lobe() as is ({KIDNEY_STIFFNESS:.0f} N/m, 0.01 N noise)", {}),
                     ("stiffness 100 N/m", dict(stiffness=100.0)), ("stiffness 200 N/m", dict(stiffness=200.0)),
                     ("filtered force noise 0.003 N", dict(noise=0.003))):
        args = dict(normal=lobe.a_priori_normal, friction=0.2, seed=1, stiffness=lobe.stiffness,
                    truth=lobe.true_height, compensate=False)
        args.update(kw)
        res = {p: shape_scan(lobe.surface, lobe.bounds, p, **args) for p in ("raster", "cycloid")}
        ra, cy = res["raster"].errors, res["cycloid"].errors
        out.append(f"| {name} | {ra['max'] * MM:.2f} | {ra['rms'] * MM:.2f} | {cy['max'] * MM:.2f} | "
                   f"{cy['rms'] * MM:.2f} | {1 - cy['max'] / ra['max']:.1%} | {res['cycloid'].kept.mean():.2f} |")
    return out


def main(quick: bool = False) -> str:
    lobe = kidney_lobe()
    frictions = (0.02, 0.3) if quick else (0.02, 0.1, 0.2, 0.3)
    seeds = (1,) if quick else (1, 2, 3)
    lines = ["## Shape scanning (diagrams/exploration/shape.py; paper Sec. 5.1, Figs. 9, 10)", "",
             f"Machine: {platform.machine()}, Python {platform.python_version()}. Phantom: kidney_lobe(), a-priori "
             f"normal error mean {lobe.a_priori_error_mean_deg:.1f} deg, std {lobe.a_priori_error_std_deg:.1f}, "
             f"max {lobe.a_priori_error_max_deg:.1f}; stiffness {KIDNEY_STIFFNESS:.0f} N/m, so the 0.075 N setpoint "
             f"alone deflects the tissue {0.075 / KIDNEY_STIFFNESS * MM:.2f} mm. Filtered force noise 0.01 N "
             "(std).", "",
             "### Cost of the full scan", ""]
    lines += cost(lobe)
    lines += ["", "### Raster against cycloid", ""]
    lines += accuracy(lobe, frictions, seeds)
    lines += ["", "### Per-line bias of the raster", ""]
    lines += per_line(lobe)
    lines += ["", "### Sensitivity", ""]
    lines += sensitivity(lobe)
    text = "\n".join(lines) + "\n"
    print(text)
    out = HERE / "results" / "shape.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two friction coefficients, one seed")
    main(parser.parse_args().quick)
