"""Loop breaks at every kind of point, sensitivities and disk margins, against python-control alone.

The diagram is a PID with a damping feedback inside a nested controller (depth 2), a moving
average in the controller, a plant at the top. The references are python-control systems built
from the parts' closed forms (control.sample_system, a z-domain PID) and joined with
control.interconnect, cut at the same connections; control.feedback for S and T,
control.disk_margins for the disks.
"""

import control
import matplotlib
import numpy as np
import pytest

from palpate.blocks import PID, Constant, Gain, MovingAverage, StateSpace, Sum
from palpate.diagrams import Diagram, DiagramError
from palpate.diagrams.analysis import (
    complementary_sensitivity, disk_margins, linearize, loop_margins, margins, sensitivity,
)

matplotlib.use("Agg")

T = 1e-3
PLANT = ([[0.0, 1.0], [-200.0, -4.0]], [[0.0], [2.0]], [[1.0, 0.0]])
KP, KI, KD, NF, DAMP, TAPS = 20.0, 40.0, 0.5, 100.0, 0.3, 8
W = np.logspace(-1, np.log10(np.pi / T) - 1e-9, 400)


def nested_loop() -> Diagram:
    """plant -> ctrl.meas -> filt -> ctrl.inner.meas -> (err.u2, damp.u); pid - damp -> ctrl.inner.u -> ctrl.cmd -> plant."""
    inner = Diagram(dt=None, name="inner")
    inner.add("err", Sum("+-"))
    inner.add("pid", PID(KP, KI, KD, derivative_filter=NF))
    inner.add("damp", Gain(DAMP))
    inner.add("out", Sum("+-"))
    inner.connect("err.y", "pid.u")
    inner.connect("pid.y", "out.u1")
    inner.connect("damp.y", "out.u2")
    inner.export_input("ref", "err.u1", width=1)
    inner.export_input("meas", "err.u2", "damp.u", width=1)
    inner.export_output("u", "out.y")
    ctrl = Diagram(dt=None, name="ctrl")
    ctrl.add("ref", Constant([0.0]))
    ctrl.add("filt", MovingAverage(TAPS))
    ctrl.add("inner", inner)
    ctrl.connect("ref.y", "inner.ref")
    ctrl.connect("filt.y", "inner.meas")
    ctrl.export_input("meas", "filt.u", width=1)
    ctrl.export_output("cmd", "inner.u")
    d = Diagram(dt=T)
    d.add("plant", StateSpace(*PLANT, 0.0, method="zoh"))
    d.add("ctrl", ctrl)
    d.connect("ctrl.cmd", "plant.u")
    d.connect("plant.y", "ctrl.meas")
    return d


def parts() -> list:
    """The loop's parts by hand: a signal per connection, one reader name per input."""
    z = control.tf([1.0, 0.0], [1.0], T)
    pid = KP + KI * T / (z - 1) + KD * NF * (z - 1) / ((1 + NF * T) * z - 1)
    plant = control.sample_system(control.ss(*PLANT, 0.0), T, "zoh")
    filt = sum(z ** -i for i in range(TAPS)) / TAPS
    return [
        control.ss(pid, inputs="e_in", outputs="c", name="pid"),
        control.ss(plant, inputs="u_in", outputs="y", name="plant"),
        control.ss(filt, inputs="y_in", outputs="m", name="filt"),
        control.ss([], [], [], [[-1.0]], T, inputs="m_err", outputs="e", name="err"),  # e = 0 - m
        control.ss([], [], [], [[DAMP]], T, inputs="m_damp", outputs="d", name="damp"),
        control.ss([], [], [], [[1.0, -1.0]], T, inputs=["c_in", "d_in"], outputs="u", name="out"),
    ]


CONNECTIONS = {  # reader input -> driver output
    "pid.e_in": "err.e", "plant.u_in": "out.u", "filt.y_in": "plant.y", "err.m_err": "filt.m",
    "damp.m_damp": "filt.m", "out.c_in": "pid.c", "out.d_in": "damp.d",
}


def cut_reference(readers: list[str], driver: str) -> control.StateSpace:
    """``L = -driver / input`` with the connections into ``readers`` cut and the input driving them all."""
    kept = [[dst, src] for dst, src in CONNECTIONS.items() if dst not in readers]
    sys = control.interconnect(parts(), connections=kept, inplist=[readers], outlist=[driver])
    return -sys


def polynomial_response(sys, w) -> np.ndarray:
    """A SISO system's response at ``w`` rad/s from its transfer function's polynomials (fast on dense grids)."""
    tf = control.tf(sys)
    z = np.exp(1j * w * T)
    return np.polyval(tf.num[0][0], z) / np.polyval(tf.den[0][0], z)


def assert_same_response(a, b, rtol=1e-8):
    ra = np.asarray(control.frequency_response(a, W).complex).reshape(-1)
    rb = np.asarray(control.frequency_response(b, W).complex).reshape(-1)
    scale = np.maximum(np.abs(rb), 1e-4 * np.abs(rb).max())
    np.testing.assert_array_less(np.abs(ra - rb), rtol * scale)


BREAKS = {
    # point: (kind, the readers it cuts, the driver)
    "ctrl.inner.pid.u": ("input port, depth 2", ["pid.e_in"], "err.e"),
    "ctrl.inner.err.u2": ("one reader of a shared signal", ["err.m_err"], "filt.m"),
    "plant.y": ("output port, top level", ["filt.y_in"], "plant.y"),
    "ctrl.filt.y": ("output port with two readers, depth 1", ["err.m_err", "damp.m_damp"], "filt.m"),
    "ctrl.meas": ("exported input, depth 1", ["filt.y_in"], "plant.y"),
    "ctrl.inner.meas": ("exported input with two targets, depth 2", ["err.m_err", "damp.m_damp"], "filt.m"),
    "ctrl.cmd": ("exported output, depth 1", ["plant.u_in"], "out.u"),
    "ctrl.inner.u": ("exported output, depth 2", ["plant.u_in"], "out.u"),
}


@pytest.mark.parametrize("point", list(BREAKS))
def test_every_kind_of_break_equals_control_interconnect_cut_at_the_same_connection(point):
    kind, readers, driver = BREAKS[point]
    L = linearize(nested_loop(), loop_break=point)
    assert L.input_labels == [point.replace(".", "_") + "[0]"], kind
    assert_same_response(L, cut_reference(readers, driver))


def test_cutting_one_reader_of_a_shared_signal_leaves_the_other_loop_closed():
    """err.u2 alone keeps the damping loop closed; the nested input cuts both: different loops."""
    one = margins(nested_loop(), loop_break="ctrl.inner.err.u2")
    both = margins(nested_loop(), loop_break="ctrl.inner.meas")
    assert abs(one.gain_margin_db - both.gain_margin_db) > 0.05
    ref = control.stability_margins(cut_reference(["err.m_err", "damp.m_damp"], "filt.m"), method="poly")
    assert both.gain_margin == pytest.approx(ref[0], rel=1e-7)


def test_unknown_nested_ports_are_named():
    with pytest.raises(DiagramError, match=r"unknown loop_break 'ctrl.inner.mes'.*did you mean.*'ctrl.inner.meas'"):
        linearize(nested_loop(), loop_break="ctrl.inner.mes")


# -- sensitivities and disks ----------------------------------------------------------------------


@pytest.mark.parametrize("point", ["ctrl.inner.pid.u", "plant.y", "ctrl.inner.meas"])
def test_sensitivity_and_complementary_sensitivity_equal_control_feedback(point):
    _, readers, driver = BREAKS[point]
    L = cut_reference(readers, driver)
    S_ref, T_ref = control.feedback(1, L), control.feedback(L, 1)
    S, Tc = sensitivity(nested_loop(), point), complementary_sensitivity(nested_loop(), point)
    assert S.kind == "sensitivity" and S.system.dt == T and Tc.at == point
    assert_same_response(S.system, S_ref)
    assert_same_response(Tc.system, T_ref)
    dense = np.linspace(0.0, np.pi / T, 40001)  # the peaks on a dense linear grid, zero frequency included
    for ours, ref in ((S, S_ref), (Tc, T_ref)):
        gain = np.abs(np.concatenate([np.asarray(control.frequency_response(ref, dense[:1]).complex).reshape(-1),
                                      polynomial_response(ref, dense[1:])]))  # the state space at z = 1 (exact)
        assert ours.peak >= gain.max() * (1 - 1e-9)
        assert ours.peak == pytest.approx(gain.max(), rel=1e-4)
        assert ours.peak_hz * 2 * np.pi == pytest.approx(dense[np.argmax(gain)], abs=3 * (dense[1] - dense[0]))
    # 1 / Ms is the distance of L from -1
    assert 1 / S.peak == pytest.approx(margins(L).stability_margin, rel=1e-7)


@pytest.mark.parametrize("skew", [0.0, 1.0, -1.0, 0.4])
def test_disk_margins_equal_control_disk_margins_on_the_same_grid(skew):
    point = "ctrl.inner.meas"
    L = cut_reference(*BREAKS[point][1:])
    dm = disk_margins(nested_loop(), point, skew=skew)
    # python-control on the default grid: ours refines between its neighbours, so at most its alpha
    alpha, gm, pm = control.disk_margins(L, dm.omega, skew=skew)
    assert dm.alpha <= alpha * (1 + 1e-12) and dm.alpha == pytest.approx(alpha, rel=1e-4)
    assert dm.skew == skew and len(dm.gain_margin_db) == 2
    lower, upper = dm.gain_margin_db
    assert lower <= 0.0 <= upper
    # the disk's real-axis ends (Seiler et al. 2020, eq. 11) from python-control's alpha
    g_min = (1 - alpha * (1 - skew) / 2) / (1 + alpha * (1 + skew) / 2)
    g_max = (1 + alpha * (1 - skew) / 2) / (1 - alpha * (1 + skew) / 2)
    assert upper == pytest.approx(20 * np.log10(g_max), rel=1e-4)
    if g_min > 0:  # python-control reports min(1/g_min, g_max) in dB, and inf once g_min <= 0
        assert lower == pytest.approx(20 * np.log10(g_min), rel=1e-4)
        assert min(-lower, upper) == pytest.approx(gm, rel=1e-4)
    else:
        assert lower == -np.inf and gm == np.inf
    assert dm.phase_margin_deg == pytest.approx(pm, rel=1e-4)
    # on a grid given by the caller, dense around the worst frequency: python-control agrees to 1e-9
    fine = 2 * np.pi * dm.frequency_hz * np.linspace(0.999, 1.001, 20001)
    alpha_fine, gm_fine, pm_fine = control.disk_margins(L, fine, skew=skew)
    ours = disk_margins(L, omega=fine, skew=skew)
    assert ours.alpha == pytest.approx(alpha_fine, rel=1e-9)
    if np.isfinite(gm_fine):
        assert min(-ours.gain_margin_db[0], ours.gain_margin_db[1]) == pytest.approx(gm_fine, rel=1e-7)
    assert ours.phase_margin_deg == pytest.approx(pm_fine, rel=1e-7)


def test_disk_margins_of_a_textbook_value():
    """L = 1 / (s + 1) continuous... here its sampled twin; S + (sigma - 1)/2 at sigma = 1 is S: alpha = 1 / Ms."""
    L = cut_reference(*BREAKS["plant.y"][1:])
    dm = disk_margins(L, skew=1.0)
    Ms = sensitivity(nested_loop(), "plant.y").peak
    assert dm.alpha == pytest.approx(1 / Ms, rel=1e-7)


def test_bad_requests_are_refused():
    with pytest.raises(DiagramError, match="SISO"):
        disk_margins(control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), T))
    with pytest.raises(DiagramError, match="skew must be a"):
        disk_margins(nested_loop(), "plant.y", skew="wide")
    with pytest.raises(DiagramError, match="at= one port name"):
        disk_margins(nested_loop())
    with pytest.raises(DiagramError, match="breaks must be"):
        loop_margins(nested_loop(), [])
    with pytest.raises(DiagramError, match="names a port twice"):
        loop_margins(nested_loop(), ["plant.y", "plant.y"])
    with pytest.raises(DiagramError, match="at must be one port name"):
        sensitivity(nested_loop(), ["plant.y"])
