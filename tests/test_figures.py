"""The reproduction's figures, drawn from small hand-built inputs: what a reader relies on.

Each test builds the data a figure function takes (not the experiment), draws it,
and checks one property of the drawing: round colour-bar ticks, shared extents,
a mean-removed error panel, instability drawn as a region, consistent names,
legible node numbers, ellipses visible as ellipses.
"""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.patches import Ellipse, Polygon, Rectangle  # noqa: E402

from palpate.diagrams.exploration.experiments import cleft as cleft_experiment  # noqa: E402
from palpate.diagrams.exploration.experiments import shape as shape_experiment  # noqa: E402
from palpate.diagrams.exploration.experiments import stability as stability_experiment  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _axes(fig, label):
    found = [ax for ax in fig.axes if ax.get_label() == label]
    assert len(found) == 1, f"expected one axes labelled {label!r}, got {[a.get_label() for a in fig.axes]}"
    return found[0]


def _colorbar_ticks(cax):
    lo, hi = sorted(cax.get_ylim())
    ticks = np.asarray(cax.yaxis.get_majorticklocs())
    return ticks[(ticks >= lo - 1e-9) & (ticks <= hi + 1e-9)]


def _is_round(ticks):
    """Every tick a multiple of 0.1 (tick * 10 an integer)."""
    return bool(np.all(np.abs(ticks * 10 - np.round(ticks * 10)) < 1e-6))


# -- Figs. 9 and 10: shape ---------------------------------------------------------


def _shape_run(pattern, bias=-1.9, seed=0, lo=-11.08, hi=-1.889, points_beyond=0.0):
    """A shape-scan result as ``shape_point(..., keep=True)`` gives it, with awkward height limits."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-10.0, 10.0, 41)
    y = np.linspace(-10.0, 10.0, 41)
    X, Y = np.meshgrid(x, y)
    truth = hi - (hi - lo) * ((X - 3) ** 2 + (Y + 2) ** 2) / ((13) ** 2 + (12) ** 2)
    pattern_err = 0.3 * np.cos(X / 3.0) * np.sin(Y / 4.0)
    fit = truth + bias + pattern_err
    n = 500
    pts = np.column_stack([rng.uniform(-10 - points_beyond, 10 + points_beyond, n),
                           rng.uniform(-10 - points_beyond, 10 + points_beyond, n), np.zeros(n)])
    sections = {}
    for dy in (-5.0, 0.0, 5.0):
        j = int(np.argmin(np.abs(y - dy)))
        sections[f"{dy:+g}"] = [x, fit[j], truth[j]]
    err = fit - truth
    return {"pattern": pattern, "grid_x_mm": x, "grid_y_mm": y, "fit_mm": fit, "truth_mm": truth,
            "points_mm": pts, "sections": sections, "centre_y_mm": 0.0,
            "max_error_mm": float(np.max(np.abs(err))), "rms_error_mm": float(np.sqrt(np.mean(err ** 2)))}


def test_fig9_colour_bar_ticks_are_round_millimetres():
    fig = shape_experiment.shape_figure(_shape_run("raster"), _shape_run("cycloid", seed=1), "test")
    cax = _axes(fig, "colorbar")
    ticks = _colorbar_ticks(cax)
    assert len(ticks) >= 3, ticks
    assert _is_round(ticks), ticks
    assert "[mm]" in cax.get_ylabel()
    assert fig.texts and "Fig. 9" in fig._suptitle.get_text()


def test_fig9_panels_a_and_b_share_extent_and_aspect():
    # the cycloid's probe points spill past the fitted grid: that must not widen panel (a)
    fig = shape_experiment.shape_figure(_shape_run("raster"), _shape_run("cycloid", seed=1, points_beyond=4.0), "test")
    a, b = _axes(fig, "(a)"), _axes(fig, "(b)")
    fig.canvas.draw()
    assert a.get_xlim() == pytest.approx(b.get_xlim())
    assert a.get_ylim() == pytest.approx(b.get_ylim())
    assert a.get_xlim() == pytest.approx((-10.0, 10.0))
    assert a.get_ylim() == pytest.approx((-10.0, 10.0))
    assert a.get_aspect() == b.get_aspect() == 1.0
    pa, pb = a.get_position(), b.get_position()
    assert pa.width == pytest.approx(pb.width, rel=1e-3) and pa.height == pytest.approx(pb.height, rel=1e-3)


def test_fig10_shows_the_error_with_its_mean_removed_beside_the_signed_error():
    run = _shape_run("cycloid", bias=-2.0)
    fig = shape_experiment.shape_error_figure(run, "test")
    signed, centred = _axes(fig, "signed"), _axes(fig, "mean removed")
    err = run["fit_mm"] - run["truth_mm"]
    s = np.asarray(signed.collections[0].get_array()).ravel()
    c = np.asarray(centred.collections[0].get_array()).ravel()
    assert np.mean(s) == pytest.approx(np.mean(err))
    assert np.mean(c) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(c, (err - err.mean()).ravel())
    # the structure fills the second panel's colour range; in the first, the bias dominates
    assert np.ptp(c) / (2 * np.max(np.abs(c))) > 0.5
    assert f"{err.mean():+.2f} mm" in centred.get_title()
    assert "Fig. 10" in fig._suptitle.get_text()
    for tag in ("signed", "mean removed"):
        cax = _axes(fig, f"colorbar {tag}")
        assert _is_round(_colorbar_ticks(cax)) and "[mm]" in cax.get_ylabel()


# -- stability_margins.png ------------------------------------------------------------


def _margins(stable_fast):
    ks = np.geomspace(10.0, 5000.0, len(stable_fast))
    out = []
    for k, st in zip(ks, stable_fast, strict=True):
        out.append({"stiffness": float(k), "points": {
            "default": {"stiffness": float(k), "gain_margin_db": 15.0, "phase_margin_deg": 80.0, "stable": True},
            "fast": {"stiffness": float(k), "gain_margin_db": 5.0 if st else -4.0,
                     "phase_margin_deg": 20.0 if st else 60.0, "stable": st}}})
    return out


def _crit(fast_critical):
    return {"default": {"kp": 0.05, "ki": 2.0, "critical": None},
            "fast": {"kp": 0.5, "ki": 10.0, "critical": fast_critical}}


def _spans(ax, gid):
    return [p for p in ax.patches if p.get_gid() == gid and isinstance(p, (Polygon, Rectangle))]


def test_stability_phase_margin_is_nan_where_unstable_and_that_interval_is_shaded():
    stable = [True, True, True, True, False, False, False]
    margins = _margins(stable)
    ks = np.array([m["stiffness"] for m in margins])
    critical = float(np.sqrt(ks[3] * ks[4]) * 0.9)
    fig = stability_experiment.stability_margins_figure(margins, _crit(critical))
    pm_ax = _axes(fig, "phase margin")
    line = [ln for ln in pm_ax.get_lines() if ln.get_gid() == "phase margin fast"]
    assert len(line) == 1
    y = np.asarray(line[0].get_ydata(), dtype=float)
    assert np.all(np.isnan(y[~np.array(stable)])) and np.all(np.isfinite(y[np.array(stable)]))
    spans = _spans(pm_ax, "unstable fast")
    assert len(spans) == 1
    x = spans[0].get_xy()[:, 0] if isinstance(spans[0], Polygon) else [spans[0].get_x(),
                                                                        spans[0].get_x() + spans[0].get_width()]
    assert min(x) == pytest.approx(ks[4] / 1e3) and max(x) == pytest.approx(ks[-1] / 1e3)  # known unstable
    band, = _spans(pm_ax, "boundary fast")  # the boundary as the grid's bracket, not as the critical point
    x = band.get_xy()[:, 0] if isinstance(band, Polygon) else [band.get_x(), band.get_x() + band.get_width()]
    assert min(x) == pytest.approx(ks[3] / 1e3) and max(x) == pytest.approx(ks[4] / 1e3)
    assert not _spans(pm_ax, "unstable default")
    labels = [h.get_label() for h in _axes(fig, "gain margin").get_legend().legend_handles]
    assert any("unstable" in lab for lab in labels)


def test_unstable_intervals_uses_the_boundary_and_the_range_ends():
    ks = [1.0, 4.0, 16.0, 64.0, 256.0]
    assert stability_experiment.sampled_unstable_intervals(ks, [True] * 5) == []
    assert stability_experiment.sampled_unstable_intervals(ks, [True, True, False, False, False], critical=10.0) == [(10.0, 256.0)]
    assert stability_experiment.sampled_unstable_intervals(ks, [False, True, True, False, True]) == [(1.0, 2.0), (32.0, 128.0)]


# -- Fig. 11: stiffness map ---------------------------------------------------------


@pytest.fixture(scope="module")
def fig11_runs():
    from palpate.diagrams.exploration.stiffness_map import MM, run_stiffness_map
    from palpate.plants.phantoms import stiffness_phantom

    ph = stiffness_phantom()
    ph_t = stiffness_phantom(tensor=True)
    eps = 0.5 * (ph.hard_stiffness - ph.soft_stiffness)
    knn = run_stiffness_map(ph, 2 * MM, 8 * MM, eps, "function", "K_nn", label="kernel search, fast path, K_nn")
    vol = run_stiffness_map(ph_t, 2 * MM, 8 * MM, 1e7, "function", "V", label="kernel search, fast path, V")
    return ph, ph_t, knn, vol


def test_fig11_title_has_its_number_and_names_what_panel_a_draws(fig11_runs):
    from palpate.diagrams.exploration.stiffness_map import plot_fig11

    ph, _, knn, _ = fig11_runs
    fig = plot_fig11(knn, ph)
    title = fig._suptitle.get_text()
    assert title.startswith("Fig. 11")
    assert "$K_{nn}" in title and "K_nn" not in title
    label = _axes(fig, "colorbar").get_ylabel()
    assert "$K_{nn}" in label and "[N/mm]" in label
    assert "$K_{nn}" in _axes(fig, "(a)").get_title()
    # what is drawn is what the search compared (on the flat phantom also K_zz, and the label says so)
    assert "K_{zz}" in label
    np.testing.assert_allclose(knn.result.criterion, knn.result.K[:, 2, 2])


def test_fig11_with_another_criterion_does_not_call_the_map_the_criterion(fig11_runs):
    from palpate.diagrams.exploration.stiffness_map import plot_fig11

    _, ph_t, _, vol = fig11_runs
    fig = plot_fig11(vol, ph_t)
    assert "Fig. 11" in fig._suptitle.get_text() and "$V$" in fig._suptitle.get_text()
    label = _axes(fig, "colorbar").get_ylabel()
    assert "K_{zz}" in label and "K_{nn}" not in label


def test_fig11b_node_numbers_are_legible(fig11_runs):
    from palpate.diagrams.exploration.stiffness_map import plot_fig11

    ph, _, knn, _ = fig11_runs
    fig = plot_fig11(knn, ph)
    b = _axes(fig, "(b)")
    numbers = [t for t in b.texts if t.get_text().isdigit()]
    assert sorted(int(t.get_text()) for t in numbers) == list(range(1, knn.result.n_nodes + 1))
    for t in numbers:
        assert t.get_fontsize() >= 7
        box = t.get_bbox_patch()
        assert box is not None and box.get_facecolor()[:3] == (1.0, 1.0, 1.0)
    # panel (b) is no smaller than panel (a)
    fig.canvas.draw()
    assert b.get_position().width >= 0.95 * _axes(fig, "(a)").get_position().width


# -- Figs. 12 and 13: cleft -----------------------------------------------------------


def _cleft_run(ratio=0.02):
    x = np.linspace(0.0, 40.0, 41)
    y = 5.0 * np.sin(2 * np.pi * x / 40.0)
    path = np.column_stack([x, y, np.zeros_like(x)])
    K = []
    for xi in x:
        t = np.array([1.0, 5.0 * 2 * np.pi / 40.0 * np.cos(2 * np.pi * xi / 40.0)])
        t /= np.linalg.norm(t)
        n = np.array([-t[1], t[0]])
        k2 = 150.0 * (np.outer(n, n) + ratio * np.outer(t, t))      # N/m, stiff across, soft along
        k3 = np.zeros((3, 3))
        k3[:2, :2] = k2
        k3[2, 2] = 200.0
        K.append(k3)
    err = np.abs(0.05 * np.sin(x))
    return {"path_mm": path, "curve_mm": path.copy(), "stiffness": np.array(K), "error_mm": err,
            "valid": np.ones(len(x), bool), "reason": "distance", "travelled_mm": 40.0, "cleft_length_mm": 40.0,
            "max_error_mm": float(err.max()), "rms_error_mm": float(np.sqrt(np.mean(err ** 2)))}


def test_fig12_path_panel_is_not_squashed_and_ellipses_are_visible_as_ellipses():
    ratio = 0.02
    fig = cleft_experiment.cleft_figure(_cleft_run(ratio), "Fig. 12: test")
    ax = _axes(fig, "path")
    fig.canvas.draw()
    assert ax.get_aspect() == 1.0
    # the path panel spans most of the figure's width
    assert ax.get_position().width > 0.75
    ellipses = [p for p in ax.patches if isinstance(p, Ellipse)]
    assert len(ellipses) == 41
    to_points = 72.0 / fig.dpi
    for e in ellipses:
        major, minor = max(e.width, e.height), min(e.width, e.height)
        assert minor / major > 3 * ratio          # at a linear scale it would be the stiffness ratio: a line
        w = ax.transData.transform([[0, 0], [major, 0]])
        assert np.ptp(w[:, 0]) * to_points > 20   # at least 20 points long on the page
    legend = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert "N/mm -> 1 mm" in legend


def test_fig12_error_panel_lines_up_with_the_path_panel():
    fig = cleft_experiment.cleft_figure(_cleft_run(), "Fig. 12: test")
    path, err = _axes(fig, "path"), _axes(fig, "error")
    fig.canvas.draw()
    assert path.get_xlim() == pytest.approx(err.get_xlim())
    assert path.get_position().x0 == pytest.approx(err.get_position().x0, abs=0.03)
    assert path.get_position().x1 == pytest.approx(err.get_position().x1, abs=0.03)


# -- Fig. 6 ----------------------------------------------------------------------------


def test_fig6_title_has_its_number():
    from types import SimpleNamespace

    from palpate.diagrams.exploration.kernel import plot_fig6

    rows = [SimpleNamespace(step_min=s, step_max=16.0, R_g=g, R_s=g) for s in (2.0, 4.0) for g in (0.1, 0.5)]
    fig = plot_fig6(rows)
    assert fig.axes[0].get_title().startswith("Fig. 6")
