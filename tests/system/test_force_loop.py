"""The 1 kHz force loop in contact (palpate.diagrams.exploration.force_stability): margins over the stiffness range,
the predicted stability boundary against nonlinear simulation, and the structure against the shape scan's
HybridForceMotion block."""

import numpy as np
import pytest

from palpate.diagrams.analysis import evaluate, linearize, margins
from palpate.diagrams.exploration import force_stability as fl
from tests.diagrams.test_analysis import padded as pad

W = np.pi / fl.CONTROL_PERIOD * np.logspace(-5, -0.01, 300)


def test_recommended_gains_hold_the_setpoint_stably_over_the_whole_stiffness_range():
    ks = [10.0, 30.0, 300.0, 3200.0, 5000.0]  # the ends, the soft side, and the smallest gain margin (~3.2 kN/m)
    points = fl.margin_sweep(ks, gains=[(fl.FORCE_KP, fl.FORCE_KI)])[(fl.FORCE_KP, fl.FORCE_KI)]
    for p in points:
        assert p.stable and p.spectral_radius < 1.0, p
        assert p.gain_margin_db > 11.0 and p.phase_margin_deg > 50.0, p
    assert min(p.gain_margin_db for p in points) == pytest.approx(11.2, abs=0.2)  # the report's figure
    assert points[0].phase_margin_deg == pytest.approx(52.3, abs=0.5)  # the smallest, at 10 N/m
    # a stiffer environment leaves less gain margin above the contact resonance's reach
    assert points[2].gain_margin_db > points[3].gain_margin_db


def test_predicted_stability_boundary_agrees_with_the_nonlinear_simulation():
    kp, ki = fl.FAST_FORCE_KP, fl.FAST_FORCE_KI
    k_crit = fl.critical_stiffness(kp, ki, k_range=(100.0, 1000.0), grid=3, rtol=0.02)
    assert k_crit is not None and 250.0 < k_crit < 500.0
    duration = 2.0
    frames = duration / 2 / fl.CONTROL_PERIOD  # between the two windows of TimeResponse
    for factor, settles in ((0.8, True), (1.25, False)):
        k = factor * k_crit
        rho = fl.spectral_radius(k, kp, ki)
        run = fl.simulate(k, kp, ki, duration=duration)
        assert (rho < 1.0) == settles and run.settled == settles, (factor, rho, run.growth)
        # the envelope grows or decays at the rate of the linearization's dominant pole
        assert run.growth == pytest.approx(rho**frames, rel=0.25)


def test_a_bisected_boundary_bracket_holds_the_closed_loop_poles_change_and_brents_boundary():
    """The pair has a stable end and an unstable end by the closed loop's own poles (setpoint to force,
    not the loop-transfer product the bisection uses), rtol apart, around critical_stiffness."""
    kp, ki = fl.FAST_FORCE_KP, fl.FAST_FORCE_KI
    k_stable, k_unstable = fl.boundary_bracket(250.0, 500.0, kp, ki, rtol=0.01)
    assert k_stable < k_unstable and k_unstable / k_stable - 1 <= 0.01
    assert np.abs(fl.closed_loop_poles(k_stable, kp, ki).z).max() < 1.0
    assert np.abs(fl.closed_loop_poles(k_unstable, kp, ki).z).max() > 1.0
    k_crit = fl.critical_stiffness(kp, ki, k_range=(100.0, 1000.0), grid=3, rtol=0.001)
    assert k_stable * (1 - 2e-3) <= k_crit <= k_unstable * (1 + 2e-3)
    with pytest.raises(ValueError, match="must give a stable"):
        fl.boundary_bracket(500.0, 250.0, kp, ki)


def test_the_stability_figure_draws_a_refined_boundary_as_its_bracket():
    from matplotlib.patches import Polygon, Rectangle

    from palpate.diagrams.exploration.experiments import stability as exp

    ks = np.geomspace(10.0, 5000.0, 7)
    stable = [True, True, True, True, False, False, False]
    assert exp.grid_brackets(ks, stable) == [(ks[3], ks[4])]
    refined = [(300.0, 300.6)]
    assert exp.bracketed_unstable_intervals(ks, stable, refined) == [(300.6, ks[-1])]
    assert exp.bracketed_unstable_intervals(ks, [False, True, True, False, False, True, True],
                                            [(ks[1], ks[0]), (ks[2], ks[3]), (ks[5], ks[4])]) == \
        [(ks[0], ks[0]), (ks[3], ks[4])]
    margins = [{"stiffness": float(k), "points": {
        name: {"stiffness": float(k), "gain_margin_db": 5.0 if st or name == "default" else -3.0,
               "phase_margin_deg": 30.0, "stable": st or name == "default"} for name in ("default", "fast")}}
        for k, st in zip(ks, stable, strict=True)]
    crit = {"default": {"kp": 0.05, "ki": 2.0, "critical": None, "brackets": [], "bracket_rtol": 0.002},
            "fast": {"kp": 0.5, "ki": 10.0, "critical": 300.3, "brackets": refined, "bracket_rtol": 0.002}}
    fig = exp.stability_margins_figure(margins, crit)
    ax = fig.axes[0]
    bands = [p for p in ax.patches if p.get_gid() == "boundary fast" and isinstance(p, (Polygon, Rectangle))]
    assert len(bands) == 1
    x = bands[0].get_xy()[:, 0] if isinstance(bands[0], Polygon) else [bands[0].get_x(),
                                                                        bands[0].get_x() + bands[0].get_width()]
    np.testing.assert_allclose([min(x), max(x)], [0.3, 0.3006])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("between 0.3 and 0.301 N/mm (bisection to 0.2 %)" in t for t in labels), labels
    assert not any(ln.get_xdata()[0] == 0.3003 for ln in ax.get_lines() if len(ln.get_xdata()) == 2)  # no point line
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_a_narrow_unstable_window_is_found_against_the_closed_loop_poles():
    """kp 0.19, ki 6 /s: unstable only in a window narrower than a coarse grid's spacing (issue 14)."""
    kp, ki = 0.19, 6.0
    ks = np.geomspace(1500.0, 6000.0, 33)
    radius = np.array([np.abs(fl.closed_loop_poles(k, kp, ki).z).max() for k in ks])
    unstable = radius > 1.0
    assert unstable.any() and not unstable[0] and not unstable[-1], "the reference sees one window inside"
    edges = np.flatnonzero(np.diff(unstable.astype(int)))
    assert len(edges) == 2

    def boundary(i):  # where the closed loop's radius crosses 1 between ks[i] and ks[i + 1], log-linearly
        a, b = radius[i] - 1.0, radius[i + 1] - 1.0
        return float(np.exp(np.log(ks[i]) + (np.log(ks[i + 1]) - np.log(ks[i])) * a / (a - b)))

    reference = (boundary(edges[0]), boundary(edges[1]))
    coarse = np.geomspace(*fl.STIFFNESS_RANGE, 9)
    assert all(fl.spectral_radius(k, kp, ki) < 1.0 for k in coarse), "a 9-point grid alone sees no instability"
    found = fl.unstable_intervals(kp, ki, grid=9)
    assert len(found) == 1
    np.testing.assert_allclose(found[0], reference, rtol=0.01)
    assert fl.critical_stiffness(kp, ki, grid=9) == pytest.approx(found[0][0])


def test_the_default_gains_are_stable_over_the_range_and_the_fast_pi_is_not():
    assert fl.unstable_intervals(grid=8) == []
    (low, high), = fl.unstable_intervals(fl.FAST_FORCE_KP, fl.FAST_FORCE_KI, grid=8)
    assert 250.0 < low < 500.0 and high == pytest.approx(fl.STIFFNESS_RANGE[1])


def test_unstable_intervals_name_bad_arguments():
    with pytest.raises(ValueError, match="k_range"):
        fl.unstable_intervals(k_range=(100.0, 10.0))
    with pytest.raises(ValueError, match="grid"):
        fl.unstable_intervals(grid=1)


def test_the_linearization_does_not_depend_on_where_in_contact_it_is_taken():
    """At the constructed equilibrium (filters empty) and after the nonlinear loop settled there."""
    k = 300.0
    sim = fl.force_loop_sim(k)
    at_start = linearize(sim, loop_break="rig.ctrl.pi.u", period=fl.CONTROL_PERIOD)
    sim.run(duration=1.5)
    assert sim.k % 5 == 0
    settled = linearize(sim, loop_break="rig.ctrl.pi.u", period=fl.CONTROL_PERIOD)
    a, b = evaluate(at_start, W)[0, 0], evaluate(settled, W)[0, 0]
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-9 * np.abs(b).max())
    assert margins(settled).gain_margin_db == pytest.approx(margins(at_start).gain_margin_db, abs=1e-4)


def test_the_library_blocks_controller_equals_the_shape_scan_controller():
    """PID + computed torque (the study's loop) against HybridForceMotion in force control: one 3 x 9 gain."""
    ports = ["p_meas.y", "v_meas.y", "f_meas.y"]
    d, out = fl.force_controller(controller="blocks")
    blocks = linearize(pad(d).compile(log=[]), ports, out)
    d, out = fl.force_controller(controller="hybrid")
    hybrid, info = linearize(d, ports, out, return_info=True)
    assert "ctrl.hybrid.mode[0]" in info.discrete_states  # the supervisor's mode stays in force control
    assert blocks.nstates == hybrid.nstates == 1  # the force integral
    w = W[::10]
    np.testing.assert_allclose(evaluate(blocks, w), evaluate(hybrid, w), rtol=1e-6, atol=1e-9)
