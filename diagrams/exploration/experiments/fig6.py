"""The Fig. 6 study: kernel-search efficiency on random criterion fields (Algorithm 1)."""

from __future__ import annotations


from ..kernel import fig6_study
from ..kernel import plot_fig6

from .base import Context, Experiment, ExperimentResult, Single, _n

def fig6_point(seed: int, quick: bool = False) -> list:
    """One seed of the Fig. 6 study (every eps and step_min), as plain dicts."""
    import numpy as np
    eps = np.geomspace(0.05, 6.0, 8 if quick else 16)
    rows = fig6_study(seeds=(seed,), eps_over_std=eps, step_mins=(2.0, 4.0) if quick else (1.0, 2.0, 4.0))
    return [dict(vars(r)) for r in rows]


def _run_fig6(ctx: Context) -> ExperimentResult:
    from types import SimpleNamespace

    import numpy as np
    seeds = ctx.seeds(2 if ctx.quick else 5)
    res = ctx.sweep(fig6_point, [{"quick": ctx.quick}], seeds)
    rows = [row for value in res.values for row in value]
    fig = plot_fig6([SimpleNamespace(**r) for r in rows])
    ctx.figure(fig, "fig06_kernel_search_efficiency.png")
    R_g = np.array([r["R_g"] for r in rows])
    R_s = np.array([r["R_s"] for r in rows])
    low = R_s[R_g <= 0.05]
    text = (f"Kernel search on random criterion fields (i.i.d. normal variations about a constant), "
            f"{len(rows)} searches over {_n(len(seeds), 'seed')}, eps from 0.05 to 6 standard deviations and "
            f"step_min of {sorted({r['step_min'] for r in rows})} with step_max {rows[0]['step_max']:g} "
            f"(arbitrary units). As in the paper's Fig. 6, R_s rises with R_g from the coarse grid's share "
            f"(R_s = {low.min() if low.size else float('nan'):.3f} at R_g <= 0.05) to 1 when nearly every pair "
            f"exceeds eps (R_s = {R_s[R_g >= 0.95].min() if np.any(R_g >= 0.95) else float('nan'):.3f} "
            f"at R_g >= 0.95).")
    return ExperimentResult(details={"rows": rows, "seeds": seeds}, text=text)


EXPERIMENT = Experiment("fig6", "Kernel search efficiency on random fields (Fig. 6)", _run_fig6, 5.0, 10.0)
SINGLE_RUNS: dict[str, Single] = {}
