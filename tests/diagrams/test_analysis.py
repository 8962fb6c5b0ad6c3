"""palpate.diagrams.analysis against independent references: scipy.signal.freqz, control.sample_system,
hand-interconnected python-control systems, analytic Jacobians, control.stability_margins, and
the compiled loop's own time response for a lifted multirate model."""

import control
import matplotlib
import numpy as np
import pytest
import scipy.signal

from palpate.blocks import (
    PID, ComputedTorque, Constant, Decimate, DiscreteIntegrator, DiscreteTransferFunction, FirstOrderLowPass, Gain, MovingAverage, Selector, StateSpace, Sum, TransferFunction, UnitDelay,
)
from palpate.blocks.paper import ImpedanceModel
from palpate.diagrams import Diagram, DiagramError
from palpate.diagrams.analysis import (
    block_jacobian, export, frequency_response, linearize, lti_blocks, margins, poles,
)
from palpate.diagrams.compiler import build_layout
from palpate.plants import CartesianRobot, ForceSensor, HeightMap, StiffnessMap, Tissue

from ..loops import feedback_loop

matplotlib.use("Agg")

T = 1e-3


def response(sys, w):
    """python-control's own frequency response of a SISO system, as a complex array."""
    return np.asarray(control.frequency_response(sys, w).complex).reshape(-1)


def assert_same_response(a, b, w, rtol=1e-9):
    """Relative error below ``rtol`` at every frequency, measured from 1e-4 of the peak (rounding rules below)."""
    ra, rb = response(a, w), response(b, w)
    scale = np.maximum(np.abs(rb), 1e-4 * np.abs(rb).max())
    np.testing.assert_array_less(np.abs(ra - rb), rtol * scale)


def one_block(block, dt=T, name="b"):
    """A laid-out (not compiled) diagram holding ``block`` with its inputs exported."""
    d = Diagram(dt)
    d.add(name, block)
    for port in block.inputs:
        d.export_input(f"in_{port}", f"{name}.{port}", width=block.inputs[port].width or 1)
    build_layout(d)
    return d


# -- export of LTI blocks ----------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 5, 40])
def test_moving_average_export_matches_freqz(n):
    d = one_block(MovingAverage(n))
    sys = export(d, "b")
    assert sys.dt == T and sys.name == "b"
    assert sys.input_labels == ["u[0]"] and sys.output_labels == ["y[0]"]
    assert sys.state_labels == [f"x[{i}]" for i in range(n - 1)]  # a delay line, not the block's ring
    w, h = scipy.signal.freqz(np.ones(n) / n, worN=512)
    np.testing.assert_allclose(response(sys, w / T), h, rtol=1e-12, atol=1e-14)
    tf = export(d, "b", form="tf")
    assert isinstance(tf, control.TransferFunction) and tf.dt == T
    np.testing.assert_allclose(response(tf, w / T), h, rtol=1e-9, atol=1e-12)


def test_discrete_transfer_function_and_lowpass_match_freqz():
    num, den = [0.2, 0.1, -0.05], [1.0, -0.9, 0.2]
    sys = export(one_block(DiscreteTransferFunction(num, den)), "b")
    w, h = scipy.signal.freqz(num, den, worN=256)
    np.testing.assert_allclose(response(sys, w / T), h, rtol=1e-12)
    lp = FirstOrderLowPass(20.0)
    sys = export(one_block(lp), "b")
    a = 1.0 - np.exp(-2 * np.pi * 20.0 * T)
    w, h = scipy.signal.freqz([a], [1.0, -(1.0 - a)], worN=256)
    np.testing.assert_allclose(response(sys, w / T), h, rtol=1e-12)


@pytest.mark.parametrize("prewarp", [None, 30.0])
def test_tustin_transfer_function_matches_control_sample_system(prewarp):
    num, den = [2.0, 30.0], [1.0, 8.0, 400.0]
    sys = export(one_block(TransferFunction(num, den, prewarp=prewarp)), "b")
    kw = {} if prewarp is None else {"prewarp_frequency": 2 * np.pi * prewarp}
    ref = control.sample_system(control.tf(num, den), T, "tustin", **kw)
    assert_same_response(sys, ref, np.logspace(-1, np.log10(np.pi / T), 300))


def test_tustin_state_space_matches_control_sample_system():
    A, B, C = [[0.0, 1.0], [-300.0, -5.0]], [[0.0], [1.0]], [[2.0, 0.5]]
    sys = export(one_block(StateSpace(A, B, C, 0.0, method="bilinear")), "b")
    ref = control.sample_system(control.ss(A, B, C, 0.0), T, "tustin")
    assert_same_response(sys, ref, np.logspace(-1, np.log10(np.pi / T), 300))
    assert sys.state_labels == ["x[0]", "x[1]"]  # the state, without the block's scratch


def test_pid_integrator_and_impedance_exports_match_their_closed_forms():
    kp, ki, kd, nf = 2.0, 30.0, 0.05, 200.0
    sys = export(one_block(PID(kp, ki, kd, derivative_filter=nf)), "b")
    assert sys.state_labels == ["i[0]", "e_prev[0]", "d_prev[0]"]
    z = control.tf([1.0, 0.0], [1.0], T)
    ref = kp + ki * T / (z - 1) + kd * nf * (z - 1) / ((1 + nf * T) * z - 1)
    w = np.logspace(0, np.log10(0.9 * np.pi / T), 200)  # below Nyquist: the impedance model has poles at z = -1
    assert_same_response(sys, ref, w, rtol=1e-8)
    sys = export(one_block(DiscreteIntegrator(gain=3.0, method="trapezoidal")), "b")
    assert_same_response(sys, 3.0 * T / 2 * (z + 1) / (z - 1), w, rtol=1e-8)
    K, Bd, M = 500.0, 2.0, 0.01
    sys = export(one_block(ImpedanceModel(K, Bd, M)), "b")
    wd = 2.0 / T * np.tan(w * T / 2.0)  # the bilinear transform's frequency warping
    G = np.asarray(control.frequency_response(sys, w).complex)  # (3, 3, n): diagonal K + j wd B - wd^2 M
    np.testing.assert_allclose(G[1, 1], K + 1j * wd * Bd - wd**2 * M, rtol=1e-9)
    np.testing.assert_allclose(G[0, 1], 0.0, atol=1e-9)


def test_export_names_dt_of_a_slower_block_and_refuses_a_nonlinear_one():
    d = Diagram(T)
    d.add("src", Constant([0.0, 0.0]))
    d.add("delay", UnitDelay(width=2, rate=5))
    d.add("mix", Gain([[1.0, 2.0]]))
    d.connect("src.y", "delay.u")
    d.connect("delay.y", "mix.u")
    sys = export(d, "delay")
    assert sys.dt == pytest.approx(5 * T) and sys.state_labels == ["x[0]", "x[1]"]
    assert sys.input_labels == ["u[0]", "u[1]"]
    gain = export(d, "mix")
    assert gain.nstates == 0 and gain.dt == pytest.approx(T)
    assert set(lti_blocks(d)) == {"delay", "mix"}
    with pytest.raises(DiagramError, match=r"'src' \(Constant\) is not LTI"):
        export(d, "src")
    with pytest.raises(DiagramError, match=r"unknown block 'dealy'.*'delay'"):
        export(d, "dealy")


# -- linearize: exact --------------------------------------------------------------------------------

PLANT = ([[0.0, 1.0], [-200.0, -4.0]], [[0.0], [2.0]], [[1.0, 0.0]])
KP, KI, KD, NF = 20.0, 40.0, 0.5, 100.0


def pid_loop() -> Diagram:
    return feedback_loop(Diagram(dt=T), "ref", {
        "pid": PID(KP, KI, KD, derivative_filter=NF),
        "plant": StateSpace(*PLANT, 0.0, method="zoh"),
        "filt": MovingAverage(8),
    })


def references():
    """The loop's parts built by hand in python-control (nothing from palpate)."""
    z = control.tf([1.0, 0.0], [1.0], T)
    C = control.ss(KP + KI * T / (z - 1) + KD * NF * (z - 1) / ((1 + NF * T) * z - 1))
    P = control.sample_system(control.ss(*PLANT, 0.0), T, "zoh")
    F = control.ss(sum(z ** -i for i in range(8)) / 8)
    return C, P, F


W = np.logspace(-1, np.log10(np.pi / T) - 1e-9, 400)


def nonzero_poles(sys):
    """Poles off z = 0, sorted: the hand-built realizations are not minimal (extra poles at 0)."""
    p = np.linalg.eigvals(sys.A)
    return np.sort_complex(p[np.abs(p) > 1e-3])


def test_linearize_closed_loop_equals_control_feedback_to_1e9():
    sys, info = linearize(pid_loop(), "ref", "plant.y", return_info=True)
    assert info.method == "exact" and info.finite_difference_blocks == [] and info.dt == T
    assert sys.dt == T and sys.input_labels == ["ref[0]"] and sys.output_labels == ["plant_y[0]"]
    assert "plant.x[0]" in sys.state_labels and "pid.i[0]" in sys.state_labels
    C, P, F = references()
    assert_same_response(sys, control.feedback(P * C, F), W)


def test_linearize_equals_control_interconnect_of_the_exported_blocks():
    d = pid_loop()
    parts = lti_blocks(d)
    ref = control.interconnect(
        list(parts.values()),
        connections=[["err.u2[0]", "filt.y[0]"], ["pid.u[0]", "err.y[0]"], ["plant.u[0]", "pid.y[0]"],
                     ["filt.u[0]", "plant.y[0]"]],
        inplist=["err.u1[0]"], outlist=["filt.y[0]"])
    assert_same_response(linearize(d, "err.u1", "filt.y"), ref, W)


def test_loop_transfer_at_a_break_equals_the_open_loop_product():
    C, P, F = references()
    L = linearize(pid_loop(), loop_break="pid.u")
    assert L.input_labels == ["pid_u[0]"] and L.output_labels == ["err_y[0]"]
    assert_same_response(L, F * P * C, W)
    # the sign convention: closing L by unit negative feedback gives the diagram's loop back
    np.testing.assert_allclose(nonzero_poles(control.feedback(L, 1)), nonzero_poles(control.feedback(P * C, F)),
                               atol=1e-9)
    # inputs/outputs with the loop open: the open-loop path from the controller's input
    opened = linearize(pid_loop(), "pid.u", "filt.y", loop_break="err.y")
    assert_same_response(opened, F * P * C, W)


def test_poles_and_frequency_response_are_plain_data_and_plot():
    C, P, F = references()
    p = poles(pid_loop(), "ref", "plant.y")
    np.testing.assert_allclose(np.sort_complex(p.z[np.abs(p.z) > 1e-3]), nonzero_poles(control.feedback(P * C, F)),
                               atol=1e-9)
    assert p.stable and p.spectral_radius < 1 and p.dt == T
    slow = np.argmin(np.where(np.abs(p.z) > 0, p.frequency_hz, np.inf))
    assert 0 < p.damping[slow] <= 1
    fr = frequency_response(pid_loop(), "ref", "plant.y", omega=W)
    assert fr.response.shape == (1, 1, W.size) and fr.frequency_hz[-1] == pytest.approx(W[-1] / (2 * np.pi))
    np.testing.assert_allclose(fr.response[0, 0], response(control.feedback(P * C, F), W), rtol=1e-9, atol=1e-13)
    assert np.isfinite(fr.phase_deg).all() and fr.magnitude_db.shape == fr.phase_deg.shape
    assert fr.plot() is not None and p.plot() is not None


# -- margins -----------------------------------------------------------------------------------------


def textbook_loop(gain: float) -> Diagram:
    """An integrating controller, a first-order plant and a unit delay: L = g T / (z - 1) * 0.2 / (z - 0.8) / z."""
    d = Diagram(dt=T)
    d.add("ref", Constant([0.0]))
    d.add("err", Sum("+-"))
    d.add("ctrl", DiscreteIntegrator(gain=gain, method="forward"))
    d.add("plant", DiscreteTransferFunction([0.0, 0.2], [1.0, -0.8]))
    d.add("delay", UnitDelay())
    d.connect("ref.y", "err.u1")
    d.connect("delay.y", "err.u2")
    d.connect("err.y", "ctrl.u")
    d.connect("ctrl.y", "plant.u")
    d.connect("plant.y", "delay.u")
    return d


@pytest.mark.parametrize("gain", [20.0, 150.0, 1500.0])
def test_margins_of_a_textbook_loop_match_control_stability_margins(gain):
    m = margins(textbook_loop(gain), loop_break="ctrl.u")
    z = control.tf([1.0, 0.0], [1.0], T)
    L = gain * T / (z - 1) * 0.2 / (z - 0.8) / z
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(L, method="poly")
    assert m.gain_margin == pytest.approx(gm, rel=1e-7)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-7, abs=1e-7)
    assert m.phase_crossover_hz * 2 * np.pi == pytest.approx(wpc, rel=1e-7)
    assert m.gain_crossover_hz * 2 * np.pi == pytest.approx(wgc, rel=1e-7)
    # python-control's polynomial stability margin is not the minimum of |1 + L|; a dense grid is the reference
    w = np.linspace(1.0, np.pi / T, 100001)
    dist = np.abs(1 + response(L, w))
    assert m.stability_margin <= dist.min() and m.stability_margin == pytest.approx(dist.min(), rel=1e-7)
    assert m.stability_margin_hz * 2 * np.pi == pytest.approx(w[np.argmin(dist)], abs=2 * (w[1] - w[0]))
    assert m.stable == (gm > 1)
    assert m.plot() is not None


def test_margins_refuse_a_mimo_loop():
    with pytest.raises(DiagramError, match="SISO"):
        margins(control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), T))


# -- finite differences and multirate: one padded set of block kinds ---------------------------------
# Every diagram here carries one idle block of each kind of the force-loop study
# (tests/system/test_force_loop.py), so all of them share that study's compiled loop.

DT = 2e-4


def padded(d: Diagram) -> Diagram:
    x = np.array([-0.05, 0.05])
    idle = {
        "pad_robot": CartesianRobot(1.0), "pad_tissue": Tissue(HeightMap(x, x, np.zeros((2, 2))),
                                                                StiffnessMap.uniform(x, x, 1.0)),
        "pad_sensor": ForceSensor(rate=1), "pad_ma": MovingAverage(2), "pad_dec": Decimate(2),
        "pad_sel": Selector([0]), "pad_sum": Sum("++"), "pad_pid": PID(), "pad_gain": Gain([[1.0, 0.0, 0.0]]),
        "pad_ct": ComputedTorque(1.0, 1.0, 1.0, rate=1),
    }
    d.add("pad_src", Constant(np.zeros(3)))
    for name, block in idle.items():
        d.add(name, block)
        for port in block.inputs:
            d.connect("pad_src.y", f"{name}.{port}")
    return d


K, C_T, MU, MASS = 800.0, 1.5, 0.2, 0.004
K_INSTANT, TAU = 1200.0, 0.05
P0, V0 = np.array([1e-3, -2e-3, -4e-4]), np.array([0.01, -0.015, 0.002])
R_S = 2.0 / 3.0  # the Tissue's default shear ratio (Mindlin)


def tissue_diagram() -> Diagram:
    x = np.array([-0.05, 0.05])
    d = Diagram(DT)
    d.add("pos", Constant(P0))
    d.add("vel", Constant(V0))
    d.add("tissue", Tissue(HeightMap(x, x, np.zeros((2, 2))), StiffnessMap.uniform(x, x, K), damping=C_T,
                           friction=MU, relaxation=(K_INSTANT, K, TAU), mass=MASS))
    d.connect("pos.y", "tissue.p")
    d.connect("vel.y", "tissue.v")
    return padded(d)


def test_finite_differences_of_the_tissue_match_its_analytic_jacobian():
    """Kelvin-Voigt with relaxation on every axis, apparent mass, a contact that sticks, flat surface.

    With the anchor a where the probe stuck, d = p - a, K = k diag(2/3, 2/3, 1):
    f = -(1 + rho) K d + rho K e - (c / k) K v - M (v_z - v_prev,z) / T e_z;
    e+ = d + (e - d) exp(-T / tau), v_prev+ = v, a+ = a (sticking). The update reads the next
    state its output kernel wrote (scratch): run without the output first, de+/dp would come out 0.
    The anchor is not reached from the inputs while the contact sticks, so it is pruned.
    """
    sim = tissue_diagram().compile(log=[])
    sim.run(steps=3)
    sys, info = linearize(sim, ["tissue.p", "tissue.v"], "tissue.f", return_info=True)
    assert info.method == "finite differences" and info.finite_difference_blocks == ["tissue"]
    assert sys.state_labels == ["tissue.surface_contact[4]", "tissue.surface_contact[5]",
                                "tissue.surface_contact[6]", "tissue.previous_velocity[2]"]
    state = sim.get_state("tissue")
    assert float(np.ravel(state["surface_contact"])[3]) == 1.0  # attached, and it sticks (no slip):
    np.testing.assert_allclose(np.ravel(state["surface_contact"])[:3], [P0[0], P0[1], 0.0], atol=1e-15)
    rho, decay = K_INSTANT / K - 1, np.exp(-DT / TAU)
    Kt = K * np.diag([R_S, R_S, 1.0])
    D = np.zeros((3, 6))
    D[:, :3] = -(1 + rho) * Kt
    D[:, 3:] = -(C_T / K) * Kt
    D[2, 5] -= MASS / DT
    C = np.zeros((3, 4))
    C[:, :3] = rho * Kt
    C[2, 3] = MASS / DT
    scale = np.abs(D).max()
    np.testing.assert_allclose(sys.D, D, rtol=1e-6, atol=1e-9 * scale)
    np.testing.assert_allclose(sys.C, C, rtol=1e-6, atol=1e-9 * scale)
    np.testing.assert_allclose(sys.A, np.diag([decay, decay, decay, 0.0]), atol=1e-9)
    B = np.zeros((4, 6))
    B[:3, :3] = (1 - decay) * np.eye(3)
    B[3, 5] = 1.0
    np.testing.assert_allclose(sys.B, B, atol=1e-9)


def test_finite_differences_of_a_sliding_robot_with_coulomb_friction_equal_the_viscous_jacobian():
    """In slip, v+ = (m v + h F - h Fc sgn) / (m + h b): Fc drops out of the Jacobian, which is lti() without it."""
    m, b, fc = 0.5, 2.0, 0.3
    d = Diagram(DT)
    d.add("force", Constant([0.1, 0.0, 0.0]))
    d.add("ext", Constant(np.zeros(3)))
    d.add("robot", CartesianRobot(m, viscous=b, coulomb=fc, v0=[0.05, -0.05, 0.02]))
    d.connect("force.y", "robot.f")
    d.connect("ext.y", "robot.f_ext")
    sim = padded(d).compile(log=[])
    sys, info = linearize(sim, "robot.f", ["robot.p", "robot.v"], prune=False, return_info=True)
    assert info.finite_difference_blocks == ["robot"]
    A, B, C, D, h = CartesianRobot(m, viscous=b).lti(dt=DT)
    np.testing.assert_allclose(sys.A, A, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(sys.B, B[:, :3], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(sys.C, C, atol=1e-12)


def test_block_jacobian_runs_output_then_update_and_flags_discrete_states():
    sim = tissue_diagram().compile(log=[])
    fb = sim.layout.by_name["tissue"]
    u = np.concatenate([P0, V0])
    jac = block_jacobian(fb, 0, sim.X[fb.x], u, sim.P[fb.p])
    states = fb.block.states
    offset = dict(zip(states, np.cumsum([0] + [np.size(v) for v in states.values()])[:-1], strict=True))
    # at tick 0 there is no previous velocity yet: the has_previous flag switches the mass term on
    assert jac.discrete_states == {offset["has_previous"]}
    decay = np.exp(-DT / TAU)
    e_z = offset["surface_contact"] + 6  # the arm's dashpot displacement along z
    assert jac.B[e_z, 2] == pytest.approx(1 - decay, rel=1e-7)  # e+ depends on this tick's displacement
    committed = sum(np.size(states[n]) for n in ("surface_contact", "wall_contacts", "active_cleft"))
    scratch = slice(offset["scratch"], offset["scratch"] + committed)
    assert np.all(jac.A[:, scratch] == 0.0)  # the scratch next state is rewritten before it is read


def multirate_diagram() -> Diagram:
    """A linear multirate loop: a 5 kHz robot axis, a 1 kHz PI on its filtered, decimated position."""
    d = Diagram(DT)
    d.add("ref", Constant([1e-3], sample_time=5 * DT))
    d.add("err", Sum("+-", sample_time=5 * DT))
    d.add("pi", PID(kp=2000.0, ki=2000.0, width=1, sample_time=5 * DT))
    d.add("axis", Gain([[1.0], [0.0], [0.0]], sample_time=5 * DT))
    d.add("ext", Constant(np.zeros(3)))
    d.add("robot", CartesianRobot(0.5, viscous=20.0))
    d.add("x", Selector([0]))
    d.add("ma", MovingAverage(10))
    d.add("dec", Decimate(5))
    d.connect("ref.y", "err.u1")
    d.connect("dec.y", "err.u2")
    d.connect("err.y", "pi.u")
    d.connect("pi.y", "axis.u")
    d.connect("axis.y", "robot.f")
    d.connect("ext.y", "robot.f_ext")
    d.connect("robot.p", "x.u")
    d.connect("x.y", "ma.u")
    d.connect("ma.y", "dec.u")
    return padded(d)


def test_simulator_target_is_the_diagram_target_and_is_left_as_it_was():
    sim = multirate_diagram().compile(log=[])
    sim.run(steps=123)
    X, S, k = sim.X.copy(), sim.S.copy(), sim.k
    # the loop opened before the decimator: a single-rate, all-LTI part
    sys, info = linearize(sim, "robot.f", "ma.y", loop_break="dec.u", return_info=True)
    np.testing.assert_array_equal(sim.X, X)
    np.testing.assert_array_equal(sim.S, S)
    assert sim.k == k and info.method == "exact" and info.k0 == k and info.blocks == ["robot", "x", "ma"]
    assert_same_response(sys, linearize(multirate_diagram(), "robot.f", "ma.y", loop_break="dec.u"), W, rtol=1e-12)
    # and with finite differences through the decimator, lifted
    linearize(sim, "ref.y", "robot.p", period=5 * DT, operating_point={"robot.v": [1e-3, 0.0, 0.0]})
    np.testing.assert_array_equal(sim.X, X)
    assert sim.k == k


def test_a_multirate_path_is_lifted_to_its_slowest_rate_unless_a_period_is_given():
    """The default period is the slowest rate on the path (here the decimator's output, 1 ms)."""
    sim = multirate_diagram().compile(log=[])
    lifted, info = linearize(sim, "ref.y", "robot.p", return_info=True)
    assert info.ticks == 5 and lifted.dt == pytest.approx(5 * DT)
    explicit = linearize(sim, "ref.y", "robot.p", period=5 * DT)
    np.testing.assert_array_equal(lifted.A, explicit.A)
    np.testing.assert_array_equal(lifted.C @ lifted.B, explicit.C @ explicit.B)
    slower = linearize(sim, "ref.y", "robot.p", period=10 * DT)  # chosen explicitly: two control periods
    assert slower.dt == pytest.approx(10 * DT)
    np.testing.assert_allclose(slower.A, explicit.A @ explicit.A, atol=1e-12)  # the two-period map
    with pytest.raises(DiagramError, match=r"period 0.0006 s is not a multiple of the period of"):
        linearize(sim, "ref.y", "robot.p", period=3 * DT)


def test_rates_whose_slowest_is_not_a_multiple_of_the_others_ask_for_a_period():
    d = Diagram(T)
    d.add("a", UnitDelay(width=1, rate=2))
    d.add("b", UnitDelay(rate=3))
    d.add("g", Gain(0.5))
    d.connect("a.y", "b.u")
    d.connect("b.y", "g.u")
    d.connect("g.y", "a.u")
    with pytest.raises(DiagramError) as info:
        linearize(d, loop_break="a.u")
    text = str(info.value)
    assert "2 ms: a" in text and "3 ms: b" in text and "period=0.006" in text
    L = linearize(d, loop_break="a.u", period=6 * T)  # a multiple of both: lifted
    assert L.dt == pytest.approx(6 * T)


def test_lifted_model_reproduces_the_compiled_loop_at_the_control_instants():
    """Linear blocks (the decimator by finite differences): the lifted 1 kHz model is exact."""
    sim = multirate_diagram().compile(log=["dec.y", "robot.p"])
    sys, info = linearize(sim, "ref.y", ["dec.y", "robot.p"], period=5 * DT, return_info=True)
    assert sys.dt == pytest.approx(5 * DT) and info.ticks == 5
    assert info.discrete_states == ["dec.phase[0]"] and "dec" in info.finite_difference_blocks
    steps = 1000
    res = sim.run(steps=steps)
    frames = steps // 5
    t, y = control.forced_response(sys, np.arange(frames) * 5 * DT, np.full(frames, 1e-3))
    np.testing.assert_allclose(y[0], res["dec.y"][::5, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[1], res["robot.p"][::5, 0], rtol=0, atol=1e-12)
    assert res["robot.p"][-1, 0] > 5e-4  # the loop did move: not a trivially zero response


# -- bad input ---------------------------------------------------------------------------------------


def test_unknown_ports_are_named_with_suggestions():
    with pytest.raises(DiagramError, match=r"unknown input 'pid.e': block 'pid' has no port 'e'.*inputs: \['u'\]"):
        linearize(pid_loop(), "pid.e", "plant.y")
    with pytest.raises(DiagramError, match=r"unknown output 'plnt.y'.*did you mean.*'plant.y'"):
        linearize(pid_loop(), "ref", "plnt.y")
    with pytest.raises(DiagramError, match=r"unknown loop_break 'nowhere'"):
        linearize(pid_loop(), loop_break="nowhere")


def test_ports_not_on_a_path_are_named():
    d = pid_loop()
    d.add("side", Constant([1.0]))
    d.add("lonely", UnitDelay())
    d.connect("side.y", "lonely.u")
    with pytest.raises(DiagramError, match=r"output\(s\) \['lonely.y'\] are reached by none of the inputs \['ref'\]"):
        linearize(d, "ref", ["plant.y", "lonely.y"])
    with pytest.raises(DiagramError, match=r"input\(s\) \['side.y'\] reach none of the outputs \['plant.y'\]"):
        linearize(d, ["ref", "side.y"], "plant.y")
    with pytest.raises(DiagramError, match=r"loop_break 'lonely.u': no loop passes through it"):
        linearize(d, loop_break="lonely.u")


def test_incomplete_or_duplicated_requests_are_refused():
    with pytest.raises(DiagramError, match="inputs and outputs"):
        linearize(pid_loop())
    with pytest.raises(DiagramError, match="got no outputs"):
        linearize(pid_loop(), "ref")
    with pytest.raises(DiagramError, match="names the port 'ref' twice"):
        linearize(pid_loop(), ["ref", "ref"], "plant.y")
    with pytest.raises(DiagramError, match="operating_point key 'pid.nothing' is neither an external input"):
        linearize(pid_loop(), "ref", "plant.y", operating_point={"pid.nothing": 1.0})
