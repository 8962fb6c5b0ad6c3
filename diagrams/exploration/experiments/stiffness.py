"""Stiffness mapping by kernel search on the two-material phantom (Fig. 11), and ``palpate palpate`` /
``palpate kernel-search``."""

from __future__ import annotations


from ..kernel import stiffness_volume
from ..palpation import palpate
from ..stiffness_map import fig11_study
from ..stiffness_map import phantom_tissue
from ..stiffness_map import plot_fig11
from ..stiffness_map import run_stiffness_map

from .base import Context, Experiment, ExperimentResult, Single, _mean, _n

def _strip_run(run):
    """A StiffnessMapRun without its per-node palpation records (light to pickle)."""
    run.result.details = []
    return run


def _run_numbers(run) -> dict:
    out = {"label": run.label, "mode": run.mode, "criterion": run.criterion, "nodes": run.n_nodes,
           "full_grid_nodes": run.result.n_full, "ratio_searched": run.result.ratio_searched,
           "failed_palpations": int(run.result.failed.sum()), "wall_s": run.wall_time,
           "simulated_s": run.result.simulated_time}
    for method, sg in run.segmentations.items():
        out[f"{method}_grid_misclassified_rate"] = sg.grid_misclassification
        out[f"{method}_node_misclassified_rate"] = sg.node_misclassification
        out[f"{method}_symmetric_difference_mm2"] = sg.symmetric_difference_area * 1e6
        out[f"{method}_symmetric_difference_fraction"] = sg.symmetric_difference_fraction
        out[f"{method}_worst_distance_mm"] = sg.max_error_distance * 1e3
    out.setdefault("nearest_grid_misclassified_rate", None)
    return out


def fig11_point(seed: int, step_min_mm: float = 1.0, step_max_mm: float = 4.0, keep: bool = False) -> dict:
    """The Fig. 11 fig11_study for one sensor-noise seed: every run's numbers (and, with ``keep``, the runs)."""
    runs = fig11_study(step_min=step_min_mm * 1e-3, step_max=step_max_mm * 1e-3, physical=True, seed=seed)
    eps = runs.pop("_eps", {})
    out = {"seed": seed, "eps": eps, "runs": {k: _run_numbers(r) for k, r in runs.items()}}
    if keep:
        out["objects"] = {k: _strip_run(runs[k]) for k in ("ks_physical", "raster_physical") if k in runs}
    return out


def _run_kernel_search(ctx: Context) -> ExperimentResult:
    from palpate.plants.phantoms import stiffness_phantom
    seeds = ctx.seeds(1 if ctx.quick else 3)
    values = ctx.sweep(fig11_point, [{"keep": True}], seeds).values
    phantom = stiffness_phantom()
    objects = values[0]["objects"]
    if "ks_physical" in objects:
        ctx.figure(plot_fig11(objects["ks_physical"], phantom), "fig11_stiffness_map_kernel_search.png")
    if "raster_physical" in objects:
        ctx.figure(plot_fig11(objects["raster_physical"], phantom), "fig11b_stiffness_map_full_raster.png")
    per_seed = [v["runs"] for v in values]
    ks = [r["ks_physical"] for r in per_seed]
    raster = [r["raster_physical"] for r in per_seed if "raster_physical" in r]
    rs = _mean(ks, "ratio_searched")
    mis = _mean(ks, "nearest_grid_misclassified_rate")
    names = list(per_seed[0])
    table = "| run | nodes | R_s | failed palpations | misclassified grid nodes | sym. difference |\n" \
            "|---|---:|---:|---:|---:|---:|\n"
    for name in names:
        rows = [r[name] for r in per_seed]
        table += (f"| {rows[0]['label']} | {_mean(rows, 'nodes'):.0f} | {100 * _mean(rows, 'ratio_searched'):.1f} % | "
                  f"{_mean(rows, 'failed_palpations'):.1f} | {100 * _mean(rows, 'nearest_grid_misclassified_rate'):.1f} % | "
                  f"{_mean(rows, 'nearest_symmetric_difference_mm2'):.1f} mm^2 |\n")
    eps = values[0]["eps"]
    text = (
        f"The 16 x 16 mm two-material phantom (Shore A 41 below a sinusoidal boundary, Shore A 27 above; "
        f"{phantom.hard_stiffness / 1e3:.2f} and {phantom.soft_stiffness / 1e3:.2f} N/mm at the probe, ratio "
        f"{phantom.stiffness_ratio:.2f}), explored by kernel search from a 4 mm to a 1 mm grid, each node palpated by "
        f"the compiled palpation diagram (the paper's 0.1 mm excitation at 0.8 / 0.9 / 1.0 Hz, RLS estimate of K, B, "
        f"M and the preload jointly). The tissue responds elastically in 3-D while the contact sticks (tangential "
        f"stiffness 2/3 of the normal one, friction {phantom.friction:g}), so the criterion is the paper's V = "
        f"s1 s2 s3 (Eq. 18) with eps = {eps.get('V', float('nan')) / 1e9:.3g} N^3/mm^3 (half the contrast of V "
        f"between the materials); the 'palpated, K_nn' row uses the normal stiffness instead (eps = "
        f"{eps.get('K_nn', float('nan')) / 1e3:.2f} N/mm). A failed palpation is one that did not converge, found no "
        f"contact or hit the force limit. Segmentation: two-means threshold, nearest explored node. Mean over "
        f"{_n(len(seeds), 'seed')}:\n\n" + table +
        f"\nThe full raster at 1 mm palpates every node (R_s = 100 %); the kernel search palpated "
        f"{100 * rs:.0f} % of them"
        + (f" for {100 * mis:.1f} % misclassified grid nodes against the raster's "
           f"{100 * _mean(raster, 'nearest_grid_misclassified_rate'):.1f} %." if raster and mis is not None else ".")
    )
    notes = {"kernel_search.ratio_searched": "Palpated, on V (Eq. 18). R_s depends on eps and on the boundary's "
                                             "length within the area; the paper's eps = 90 N^3/mm^3 was on V of its "
                                             "measured tensors.",
             "kernel_search.misclassified_rate": "Full-resolution grid nodes labelled by the nearest explored node."}
    return ExperimentResult(values={"kernel_search.ratio_searched": rs, "kernel_search.misclassified_rate": mis},
                            details={"seeds": seeds, "eps_si": eps, "runs": per_seed,
                                     "full_raster_misclassified_rate": _mean(raster, "nearest_grid_misclassified_rate")
                                     if raster else None},
                            notes=notes, text=text)


def _phantom_point(x_mm: float, y_mm: float):
    import numpy as np

    from palpate.plants.phantoms import stiffness_phantom

    phantom = stiffness_phantom()
    x, y = x_mm * 1e-3, y_mm * 1e-3
    return phantom, np.array([x, y, float(phantom.surface.height(x, y))]), np.asarray(phantom.surface.normal(x, y))


def _single_palpate(params: dict, ctx: Context) -> ExperimentResult:
    import numpy as np
    phantom, point, normal = _phantom_point(params["x_mm"], params["y_mm"])
    r = palpate(phantom_tissue(phantom), point, normal, amplitude=params["amplitude_mm"] * 1e-3,
                frequencies=params["frequencies"], seed=params["seed"])
    hard = bool(phantom.is_hard(point[0], point[1]))
    true_k = phantom.hard_stiffness if hard else phantom.soft_stiffness
    values = {"status": r.status, "failed": bool(r.failed), "K_n_per_mm": np.asarray(r.K) / 1e3,
              "B_ns_per_mm": np.asarray(r.B) / 1e3, "M_kg": np.asarray(r.M), "V_n3_per_mm3": r.V / 1e9,
              "K_nn_n_per_mm": r.K_nn / 1e3, "true_K_nn_n_per_mm": true_k / 1e3,
              "material": "Shore A 41 (hard)" if hard else "Shore A 27 (soft)", "duration_s": r.duration}
    with np.printoptions(precision=4, suppress=True):
        text = (f"palpation at ({params['x_mm']:g}, {params['y_mm']:g}) mm of the two-material phantom "
                f"({values['material']}): {r.status}, {r.duration:.2f} s simulated\n"
                f"  K_nn {r.K_nn / 1e3:.4f} N/mm (true {true_k / 1e3:.4f} N/mm), V {r.V / 1e9:.4g} N^3/mm^3\n"
                f"  K [N/mm]\n{np.asarray(r.K) / 1e3}\n  B [N s/mm]\n{np.asarray(r.B) / 1e3}\n  M [kg]\n{np.asarray(r.M)}")
    return ExperimentResult(values=values, text=text)


def _single_kernel_search(params: dict, ctx: Context) -> ExperimentResult:
    from palpate.plants.phantoms import stiffness_phantom
    import numpy as np

    tensor = params["criterion"] == "V" and params["mode"] == "function"
    phantom = stiffness_phantom(tensor=tensor)
    if params["eps"] is None:  # half the contrast between the materials
        d = np.diag([2 / 3, 2 / 3, 1.0])  # a scalar map is isotropic in the Tissue, shear ratio 2/3
        eps = (0.5 * (phantom.hard_stiffness - phantom.soft_stiffness) if params["criterion"] == "K_nn" else
               0.5 * (stiffness_volume(d * phantom.hard_stiffness) - stiffness_volume(d * phantom.soft_stiffness)))
    else:
        eps = params["eps"] * (1e3 if params["criterion"] == "K_nn" else 1e9)
    run = run_stiffness_map(phantom, params["step_min_mm"] * 1e-3, params["step_max_mm"] * 1e-3, eps, params["mode"],
                  params["criterion"], seed=params["seed"])
    ctx.figure(plot_fig11(_strip_run(run), phantom), "fig11_stiffness_map.png")
    numbers = _run_numbers(run)
    unit = "N/mm" if params["criterion"] == "K_nn" else "N^3/mm^3"
    shown = eps / (1e3 if params["criterion"] == "K_nn" else 1e9)
    text = (f"kernel search of the two-material phantom ({params['mode']}, criterion {params['criterion']}, "
            f"eps {shown:.4g} {unit}, {params['step_max_mm']:g} -> {params['step_min_mm']:g} mm):\n"
            f"  {numbers['nodes']} nodes of {numbers['full_grid_nodes']} (R_s = {100 * numbers['ratio_searched']:.1f} %), "
            f"{numbers['failed_palpations']} failed palpations\n"
            f"  misclassified full-grid nodes {100 * numbers['nearest_grid_misclassified_rate']:.1f} %, symmetric "
            f"difference {numbers['nearest_symmetric_difference_mm2']:.1f} mm^2")
    return ExperimentResult(values=numbers, details={"eps_si": eps}, text=text)


EXPERIMENT = Experiment("kernel_search", "Stiffness map by kernel search, two-material phantom (Fig. 11)",
                        _run_kernel_search, 35.0, 45.0)
SINGLE_RUNS = {"palpate": Single("palpate", _single_palpate),
               "kernel-search": Single("kernel-search", _single_kernel_search)}
