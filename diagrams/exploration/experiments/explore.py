"""The whole system on an unknown organ (shape, stiffness on the estimated surface, features), and
``palpate explore``."""

from __future__ import annotations

import math

from ..pipeline import explore_phantom
from ..pipeline import explore_report
from ..pipeline import explore_study
from ..pipeline import plot_exploration

from .base import Context, Experiment, ExperimentResult, Single, _n

def _run_explore(ctx: Context) -> ExperimentResult:
    import numpy as np
    seeds = ctx.seeds(1 if ctx.quick else 3)
    organs = ("two-material",) if ctx.quick else ("two-material", "kidney-inclusion")
    grid = [{"phantom": name, "quick": ctx.quick, "keep": True} for name in organs]
    rows = ctx.sweep(explore_study, grid, seeds).values
    for name in organs:
        first = next(r for r in rows if r["phantom"] == name)
        truth = explore_phantom(name).truth
        fig = plot_exploration(first["result"], first["score"], truth,
                   title=f"explore() on the {name} phantom, seed {first['seed']}: the estimated surface, the stiffness "
                         f"map palpated on it, the followed boundary (dashed: the truth)")
        ctx.figure(fig, f"explore_{name.replace('-', '_')}.png")
    light = [{k: v for k, v in r.items() if k not in ("result", "score")} for r in rows]
    head = [r for r in light if r["phantom"] == "two-material"]

    def mean(key):
        vals = [r[key] for r in head if r.get(key) is not None and math.isfinite(r[key])]
        return float(np.mean(vals)) if vals else None

    values = {"explore.surface_max_error_mm": mean("surface_max_error_mm"),
              "explore.misclassified_rate": mean("misclassified_rate"),
              "explore.feature_path_error_mm": mean("feature_path_error_mm"),
              "explore.palpations": mean("palpations"), "explore.simulated_s": mean("simulated_s"),
              "explore.path_length_m": mean("path_length_m")}
    truth_rates = [r["truth_experiment"]["misclassified_rate"] for r in head if "truth_experiment" in r]
    notes = {"explore.misclassified_rate": (
        "Palpations on the estimated surface; the ground-truth placement of the kernel_search experiment gives "
        f"{100 * float(np.mean(truth_rates)):.1f} % (mean over {_n(len(truth_rates), 'seed')}, same phantom)."
        if truth_rates else "")}
    text = ("`explore(tissue, area)` on organs it was not described to: a touch-down, a cycloid shape scan, the "
            "kernel search with every node on the estimated surface along the estimated normal, and the "
            "stiffness boundary it found followed by a predictor-corrector (Algorithm 2 with the stiffness "
            "contrast in place of the force). "
            + ("`--quick` scans with 3 mm between lines (2 mm in the full run) and explores the two-material "
               "phantom only. " if ctx.quick else "")
            + f"{_n(len(seeds), 'seed')} per organ.\n\n" + explore_report(light))
    return ExperimentResult(values=values, details={"seeds": seeds, "runs": light}, notes=notes, text=text)


def _single_explore(params: dict, ctx: Context) -> ExperimentResult:
    area = None if params["area_mm"] is None else tuple(1e-3 * v for v in params["area_mm"])
    run = explore_study(params["phantom"], params["seed"], area=area, quick=params["quick"], pattern=params["pattern"],
                references=False, keep=True)
    r, score = run.pop("result"), run.pop("score")
    ctx.figure(plot_exploration(r, score, explore_phantom(params["phantom"]).truth), "explore.png")
    values = {k: v for k, v in run.items() if k not in ("stages", "feature_errors")}
    text = (f"explore() on the {params['phantom']} phantom (seed {params['seed']}): {r.summary()}\n"
            f"  {r.features_note}\n"
            f"  against the truth: surface max error {run['surface_max_error_mm']:.3f} mm, misclassified "
            f"{100 * run['misclassified_rate']:.1f} % of {run['grid_nodes']} grid nodes, feature path error "
            + ("—" if run["feature_path_error_mm"] is None else f"{run['feature_path_error_mm']:.3f} mm"))
    return ExperimentResult(values=values, details={"stages": run["stages"], "feature_errors": run["feature_errors"]},
                            text=text)


EXPERIMENT = Experiment("explore", "The whole system on an unknown organ: shape, stiffness on the estimated surface, "
                        "features", _run_explore, 20.0, 90.0)
SINGLE_RUNS = {"explore": Single("explore", _single_explore)}
