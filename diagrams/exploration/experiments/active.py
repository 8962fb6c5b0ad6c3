"""Active palpation (beyond the paper, issue 16): a Gaussian-process level-set planner against the
kernel search and a full raster on three phantoms, and ``palpate active-search``."""

from __future__ import annotations


from ..planner_study import (
    STUDY_PHANTOMS, active_study, active_study_summary, active_study_table, plot_active_study,
)
from .base import Context, Experiment, ExperimentResult, Single

HEADLINE_PHANTOM = "Fig. 11 two materials"
"""The phantom of the ``active.*`` summary keys (physical palpation)."""
ACTIVE_PHANTOMS = {"fig11": "Fig. 11 two materials", "round": "round inclusion", "two": "two inclusions"}
"""``palpate active-search --phantom`` -> the study's phantom name."""


def _plain_row(r) -> dict:
    return {"phantom": r.phantom, "planner": r.planner, "mode": r.mode, "relative_noise": r.relative_noise,
            "seed": r.seed, "palpated": r.n_palpated, "grid_nodes": r.n_grid, "misclassified": r.misclassified,
            "ratio_palpated": r.ratio_palpated, "misclassified_rate": r.misclassified_rate,
            "simulated_s": r.simulated_s, "move_s": r.move_s, "travel_m": r.travel_m, "stop": r.stop_reason,
            "wall_s": r.wall_s}


def _verdict(rows) -> str:
    """One sentence per phantom: the active planner's physical run against the kernel search's."""
    out = []
    for name in dict.fromkeys(r.phantom for r in rows):
        def pick(planner):
            sel = [r for r in rows if r.phantom == name and r.planner == planner]
            phys = [r for r in sel if r.mode == "physical"]
            return (phys or sel or [None])[0]

        act, ker = pick("active"), pick("kernel")
        if act is None:
            continue
        text = (f"{name} ({act.mode}): active {100 * act.ratio_palpated:.1f} % palpated, "
                f"{100 * act.misclassified_rate:.2f} % misclassified, {act.simulated_s:.0f} s")
        if ker is not None:
            text += (f"; kernel search {100 * ker.ratio_palpated:.1f} %, {100 * ker.misclassified_rate:.2f} %, "
                     f"{ker.simulated_s:.0f} s")
        out.append(text)
    return "; ".join(out) + "."


def _run_active(ctx: Context) -> ExperimentResult:
    quick = ctx.quick
    seeds = ctx.seeds(1 if quick else 5)
    noise = (0.05,) if quick else (0.05, 0.1)
    planners = ("raster", "kernel", "active")
    physical_planners = ("kernel", "active") if quick else planners  # the quick run leaves the 289-node raster out
    physical_names = [HEADLINE_PHANTOM] if quick else list(STUDY_PHANTOMS)
    ctx.progress.total(len(STUDY_PHANTOMS) * len(seeds) * len(noise) * len(planners)
                       + len(physical_names) * len(physical_planners))

    def tick(row):
        ctx.progress.advance()

    rows = active_study(seeds=seeds, relative_noise=noise, physical=False, planners=planners, progress=tick)
    rows += active_study(phantoms={n: STUDY_PHANTOMS[n] for n in physical_names}, seeds=(), relative_noise=(),
                         physical=True, planners=physical_planners, progress=tick)
    ctx.figure(plot_active_study(rows), "active_search.png")
    values = active_study_summary(rows, HEADLINE_PHANTOM)
    text = ("A Gaussian-process level-set planner (`palpate.diagrams.exploration.active`) against the "
            "kernel search and a full raster on the 1 mm grid of three 16 x 16 mm phantoms; function fields "
            f"(the phantom's stiffness tensor with relative noise {', '.join(f'{n:g}' for n in noise)}, "
            f"{len(seeds)} seed{'s' if len(seeds) != 1 else ''}) and physical palpation "
            f"({'the Fig. 11 phantom' if quick else 'every phantom'}); time is the palpations' simulated time plus "
            "straight moves at 5 mm/s. " + _verdict(rows) + "\n\n" + active_study_table(rows))
    notes = {"active.ratio_searched": "The kernel search palpated 36 % of the same grid (Fig. 11)."}
    return ExperimentResult(values=values, details={"rows": [_plain_row(r) for r in rows]}, notes=notes, text=text)


def _single_active_search(params: dict, ctx: Context) -> ExperimentResult:
    name = ACTIVE_PHANTOMS[params["phantom"]]
    physical = params["mode"] == "physical"
    planners = ("kernel", "active") if params["compare"] else ("active",)
    rows = active_study(phantoms={name: STUDY_PHANTOMS[name]}, seeds=(params["seed"],),
                        relative_noise=() if physical else (params["relative_noise"],), physical=physical,
                        planners=planners)
    ctx.figure(plot_active_study(rows), "active_search.png")
    act = next(r for r in rows if r.planner == "active")
    values = {"phantom": name, "mode": params["mode"], "palpated": act.n_palpated, "grid_nodes": act.n_grid,
              "ratio_palpated": act.ratio_palpated, "misclassified": act.misclassified,
              "misclassified_rate": act.misclassified_rate, "simulated_s": act.simulated_s,
              "stop": act.stop_reason}
    text = (f"active search of the {name} phantom ({params['mode']}): {act.n_palpated} of {act.n_grid} nodes "
            f"palpated ({100 * act.ratio_palpated:.1f} %), {act.misclassified} misclassified "
            f"({100 * act.misclassified_rate:.2f} %), {act.simulated_s:.0f} s simulated (palpations and moves), "
            f"stopped: {act.stop_reason}")
    if params["compare"]:
        text += "\n" + active_study_table(rows)
    return ExperimentResult(values=values, details={"rows": [_plain_row(r) for r in rows]}, text=text)


EXPERIMENT = Experiment("active", "Active palpation: Gaussian-process level-set search against the kernel search",
                        _run_active, 25.0, 150.0)
SINGLE_RUNS = {"active-search": Single("active-search", _single_active_search)}

