"""Stiffness from the shape scan itself (beyond the paper, issue 15): the one-scan stiffness map of the
two-material phantom, beside the kernel search's, with no discrete palpation."""

from __future__ import annotations

from palpate.plants.phantoms import stiffness_phantom

from ..continuous_scan import figure_stiffness_map, stiffness_scan
from ..stiffness_map import run_stiffness_map, volume_contrast
from .base import Context, Experiment, ExperimentResult


def scan_stiffness_point(seed: int) -> dict:
    """One compensated raster scan of the phantom (1 mm lines) and its map; plain data."""
    return stiffness_scan(seed)


def _run_scan_stiffness(ctx: Context) -> ExperimentResult:
    seeds = ctx.seeds(1 if ctx.quick else 3)
    maps = ctx.sweep(scan_stiffness_point, None, seeds).values
    phantom = stiffness_phantom(tensor=True)
    v_hard, v_soft = volume_contrast(phantom)
    kernel = run_stiffness_map(phantom, 1e-3, 4e-3, 0.5 * (v_hard - v_soft), "function", "V", seed=seeds[0])
    ctx.figure(figure_stiffness_map(maps[0], kernel_search=kernel.result), "scan_stiffness_map.png")
    rates = [m["misclassified_rate"] for m in maps]
    first = maps[0]
    text = ("One compensated raster scan of the two-material phantom (16 x 16 mm, lines 1 mm apart, a "
            f"{first['settings']['frequency']:g} Hz excitation of {first['settings']['amplitude']:g} N on the force "
            f"set-point, forgetting time constant {first['settings']['time_constant']:g} s) gives its stiffness "
            "map with no discrete palpation; the two-means split of the map segments it as the kernel search's "
            f"map is. Misclassified nodes of the 1 mm grid: {', '.join(f'{100 * r:.1f} %' for r in rates)} "
            f"(seed{'s' if len(seeds) > 1 else ''} {', '.join(str(s) for s in seeds)}), in "
            f"{first['simulated_s']:.0f} s of simulated scanning; hard nodes "
            f"{first['hard_nodes_mean'] / 1e3:.2f} +- {first['hard_nodes_std'] / 1e3:.2f} N/mm (true "
            f"{first['hard_stiffness'] / 1e3:.2f}), soft {first['soft_nodes_mean'] / 1e3:.2f} +- "
            f"{first['soft_nodes_std'] / 1e3:.2f} N/mm (true {first['soft_stiffness'] / 1e3:.2f}). The figure's "
            "third panel is the kernel search of the same phantom (function field).")
    values = {"scan_stiffness.misclassified_rate": float(sum(rates) / len(rates))}
    notes = {"scan_stiffness.misclassified_rate": "The kernel search's palpations misclassify 0.35 %."}
    details = {"seeds": seeds, "maps": [{k: v for k, v in m.items() if k not in ("K", "K_std")} for m in maps]}
    return ExperimentResult(values=values, details=details, notes=notes, text=text)


EXPERIMENT = Experiment("scan_stiffness", "Stiffness from one continuous scan, no palpation (beyond the paper)",
                        _run_scan_stiffness, 10.0, 45.0)
SINGLE_RUNS: dict = {}
