"""LTI blocks against scipy.signal (dlsim, lfilter, cont2discrete, freqz) and python-control."""

import control as ct
import numpy as np
import pytest
import scipy.signal
from hypothesis import HealthCheck, given, settings, strategies as st

from palpate.blocks.lti import DiscreteStateSpace, DiscreteTransferFunction, StateSpace, TransferFunction
from palpate.blocks.sources import Playback
from tests import padding
from tests.padding import pad
from palpate.diagrams import Diagram, DiagramError

DT = 0.01
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def compile_padded(d: Diagram, **kw):
    """Compile ``d`` padded to the 'linear' test group's block kinds (tests/padding.py)."""
    return pad(d, 'linear').compile(**kw)


def run_block(block, u, dt=DT, steps=None):
    """Play ``u`` (rows = ticks) into ``block.u``; returns (``y`` of shape (ticks, width), simulator)."""
    return padding.run_block(block, u, "linear", dt, steps)


def random_stable(rng, n, radius=0.95):
    A = rng.normal(size=(n, n))
    rho = np.max(np.abs(np.linalg.eigvals(A))) if n else 1.0
    return A * (radius * rng.uniform(0.3, 1.0) / rho)


def response(lti, omega):
    """Frequency response of an lti() tuple via python-control, shape (outputs, inputs, len(omega))."""
    A, B, C, D, T = lti
    return ct.ss(A, B, C, D, T).frequency_response(omega).complex.reshape(D.shape[0], D.shape[1], -1)


# -- DiscreteStateSpace ---------------------------------------------------------------------


@SETTINGS
@given(n=st.integers(1, 4), m=st.integers(1, 3), q=st.integers(1, 3), with_d=st.booleans(),
       ticks=st.integers(1, 60), seed=st.integers(0, 2**32 - 1))
def test_discrete_state_space_equals_dlsim(n, m, q, with_d, ticks, seed):
    rng = np.random.default_rng(seed)
    A, B, C = random_stable(rng, n), rng.normal(size=(n, m)), rng.normal(size=(q, n))
    D = rng.normal(size=(q, m)) if with_d else np.zeros((q, m))
    x0 = rng.normal(size=n)
    u = rng.normal(size=(ticks, m))
    block = DiscreteStateSpace(A, B, C, D, x0=x0)
    assert block.has_feedthrough("u", "y") == with_d
    y, _ = run_block(block, u)
    _, ref, _ = scipy.signal.dlsim((A, B, C, D, DT), u, x0=x0)
    np.testing.assert_allclose(y, ref.reshape(ticks, q), rtol=1e-10, atol=1e-12)


def test_discrete_state_space_without_states_is_a_gain():
    D = np.array([[1.0, -2.0], [0.5, 3.0], [0.0, 1.0]])
    u = np.random.default_rng(1).normal(size=(10, 2))
    y, _ = run_block(DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((3, 0)), D), u)
    np.testing.assert_allclose(y, u @ D.T, rtol=1e-14)


def test_discrete_state_space_lti_is_exact_with_the_period():
    rng = np.random.default_rng(2)
    A, B, C, D = random_stable(rng, 3), rng.normal(size=(3, 2)), rng.normal(size=(1, 3)), rng.normal(size=(1, 2))
    b = DiscreteStateSpace(A, B, C, D, rate=4)
    assert b.lti()[4] is True
    b = run_block(b, np.zeros((2, 2)))[1].block("b")
    lA, lB, lC, lD, T = b.lti()
    for got, want in zip((lA, lB, lC, lD), (A, B, C, D)):
        np.testing.assert_array_equal(got, want)
    assert T == pytest.approx(4 * DT)
    omega = np.array([0.5, 5.0, 50.0])
    _, h = scipy.signal.dfreqresp(scipy.signal.dlti(A, B[:, :1], C, D[:, :1], dt=T), w=omega * T)
    np.testing.assert_allclose(response(b.lti(), omega)[0, 0], h, rtol=1e-10)


def test_state_space_without_d_closes_a_loop_on_itself():
    """x[k+1] = A x + B y, y = C x: the closed loop is (A + B C)^k x0, no delay needed."""
    A, B, C = np.array([[0.5, 0.2], [0.0, 0.7]]), np.array([[0.1], [0.3]]), np.array([[1.0, -1.0]])
    x0 = np.array([1.0, 2.0])
    d = Diagram(DT)
    d.add("p", DiscreteStateSpace(A, B, C, 0.0, x0=x0))
    d.connect("p.y", "p.u")
    y = compile_padded(d, log=["p.y"]).run(steps=15)["p.y"][:, 0]
    Acl = A + B @ C
    ref = [(C @ np.linalg.matrix_power(Acl, k) @ x0)[0] for k in range(15)]
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-16)
    d2 = Diagram(DT)
    d2.add("p", DiscreteStateSpace(A, B, C, 0.1, x0=x0))
    d2.connect("p.y", "p.u")
    with pytest.raises(DiagramError, match="p.y"):
        d2.compile()


@pytest.mark.parametrize("how", ["rate", "sample_time"])
def test_discrete_state_space_at_rate_5_updates_every_5_ticks_and_holds(how):
    kw = {"rate": 5} if how == "rate" else {"sample_time": 5 * DT}
    A, B, C = np.array([[1.0]]), np.array([[1.0]]), np.array([[1.0]])     # a running sum of its inputs
    u = np.arange(1.0, 31.0)
    y, sim = run_block(DiscreteStateSpace(A, B, C, 0.0, **kw), u)
    # x is updated at ticks 0, 5, 10, ... with u[0], u[5], ...; y holds between updates
    sums = np.concatenate([[0.0], np.cumsum(u[0:30:5])])[:6]
    np.testing.assert_array_equal(y[:, 0], np.repeat(sums, 5))
    assert sim.get_state("b")["x"][0] == u[0:30:5].sum()


def test_discrete_state_space_set_param_without_recompiling():
    u = np.ones((10, 1))
    b = DiscreteStateSpace([[0.5]], [[1.0]], [[1.0]], 0.0)
    _, sim = run_block(b, u)
    sim.reset()
    sim.set_param("b.A", [[0.9]])
    y = sim.run(steps=10)["b.y"]
    _, ref, _ = scipy.signal.dlsim(([[0.9]], [[1.0]], [[1.0]], [[0.0]], DT), u)
    np.testing.assert_allclose(y, ref, rtol=1e-13)
    with pytest.raises(ValueError, match="D"):
        sim.set_param("b.D", [[1.0]])     # built without feedthrough


@pytest.mark.parametrize(
    "args, field",
    [(([[1.0, 2.0]], [[1.0]], [[1.0]]), "A must be square"),
     (([[1.0]], [[1.0], [2.0]], [[1.0]]), "B must have 1 rows"),
     (([[1.0]], [[1.0]], [[1.0, 2.0]]), "C must have 1 columns"),
     (([[1.0]], [[1.0]], [[1.0]], [[1.0, 2.0]]), "D must have shape"),
     (([[1.0, 0.0, 0.0]], [[1.0]], [[1.0]]), "A must be square"),
     (([[np.inf]], [[1.0]], [[1.0]]), "A must be finite")],
)
def test_state_space_bad_shapes_name_the_field(args, field):
    for cls in (DiscreteStateSpace, StateSpace):
        with pytest.raises(ValueError, match=field):
            cls(*args)


def test_state_space_bad_x0_and_method_name_the_field():
    with pytest.raises(ValueError, match="x0"):
        DiscreteStateSpace([[1.0]], [[1.0]], [[1.0]], x0=[1.0, 2.0])
    with pytest.raises(ValueError, match="method"):
        StateSpace([[1.0]], [[1.0]], [[1.0]], method="euler")
    with pytest.raises(ValueError, match="prewarp"):
        StateSpace([[1.0]], [[1.0]], [[1.0]], method="zoh", prewarp=1.0)
    with pytest.raises(ValueError, match="prewarp"):
        StateSpace([[1.0]], [[1.0]], [[1.0]], prewarp=-1.0)


# -- DiscreteTransferFunction -------------------------------------------------------------------


@SETTINGS
@given(nb=st.integers(1, 5), na=st.integers(1, 5), b0_zero=st.booleans(), width=st.integers(1, 3),
       ticks=st.integers(1, 80), seed=st.integers(0, 2**32 - 1))
def test_discrete_transfer_function_equals_lfilter(nb, na, b0_zero, width, ticks, seed):
    rng = np.random.default_rng(seed)
    b = rng.normal(size=nb)
    if b0_zero and nb > 1:
        b[0] = 0.0
    poles = rng.uniform(0.0, 0.9, na - 1) * np.exp(1j * rng.uniform(0, np.pi, na - 1))
    a = np.real(np.poly(np.concatenate([poles[: (na - 1) // 2], np.conj(poles[: (na - 1) // 2]),
                                        np.abs(poles[(na - 1) // 2: na - 1 - (na - 1) // 2])])))
    a = a * rng.uniform(0.5, 2.0) * rng.choice([-1.0, 1.0])
    u = rng.normal(size=(ticks, width))
    block = DiscreteTransferFunction(b, a)
    assert block.has_feedthrough("u", "y") == (b[0] != 0.0)
    y, _ = run_block(block, u)
    ref = scipy.signal.lfilter(b, a, u, axis=0)
    np.testing.assert_allclose(y, ref, rtol=1e-11, atol=1e-12 * max(1.0, np.abs(ref).max()))


def test_discrete_transfer_function_lti_against_freqz():
    b, a = [0.2, 0.5, -0.1], [1.0, -1.2, 0.5, -0.05]
    blk = DiscreteTransferFunction(b, a, width=2, rate=3)
    blk = run_block(blk, np.zeros((2, 2)))[1].block("b")
    lti = blk.lti()
    T = 3 * DT
    assert lti[4] == pytest.approx(T)
    omega = np.array([0.1, 3.0, 30.0, 100.0])
    _, h = scipy.signal.freqz(b, a, worN=omega * T)
    H = response(lti, omega)
    np.testing.assert_allclose(H[0, 0], h, rtol=1e-10)
    np.testing.assert_allclose(H[1, 1], h, rtol=1e-10)
    assert np.abs(H[0, 1]).max() < 1e-14


def test_discrete_transfer_function_pure_gain_and_set_param():
    u = np.random.default_rng(3).normal(size=(12, 2))
    y, sim = run_block(DiscreteTransferFunction([3.0], [2.0]), u)
    np.testing.assert_allclose(y, 1.5 * u, rtol=1e-15)
    sim.reset()
    sim.set_param("b.num", [-1.0])
    np.testing.assert_allclose(sim.run(steps=12)["b.y"], -0.5 * u, rtol=1e-15)
    with pytest.raises(ValueError, match="den"):
        sim.set_param("b.den", [0.0])


def test_discrete_transfer_function_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match=r"den\[0\]"):
        DiscreteTransferFunction([1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="num"):
        DiscreteTransferFunction([], [1.0])
    with pytest.raises(ValueError, match="den"):
        DiscreteTransferFunction([1.0], [[1.0, 2.0]])


# -- StateSpace (continuous) ------------------------------------------------------------------

MSD = (np.array([[0.0, 1.0], [-200.0, -4.0]]), np.array([[0.0], [2.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))


@pytest.mark.parametrize("method", ["zoh", "bilinear"])
def test_state_space_matches_cont2discrete_and_dlsim(method):
    A, B, C, D = MSD
    T = 2 * DT
    blk = StateSpace(A, B, C, D, method=method, rate=2)
    assert blk.has_feedthrough("u", "y") == (method == "bilinear")
    ref_sys = scipy.signal.cont2discrete((A, B, C, D), T, method=method)
    for got, want in zip(blk.discrete(DT), ref_sys[:4]):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    u = np.random.default_rng(4).normal(size=(60, 1))
    y, _ = run_block(blk, u)
    _, ref, _ = scipy.signal.dlsim(ref_sys, u[::2])
    np.testing.assert_allclose(y[::2], ref.reshape(-1, 1), rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(y[1::2], y[::2])         # held between block ticks


def test_state_space_zoh_step_response_is_exact_at_the_samples():
    tau = 0.07
    blk = StateSpace([[-1.0 / tau]], [[1.0 / tau]], [[1.0]], 0.0, method="zoh")
    y, _ = run_block(blk, np.ones(40))
    k = np.arange(40)
    np.testing.assert_allclose(y[:, 0], 1.0 - np.exp(-k * DT / tau), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("prewarp", [None, 3.0, 20.0])
def test_state_space_bilinear_against_control_sample_system(prewarp):
    A, B, C, D = MSD
    blk = StateSpace(A, B, C, D, prewarp=prewarp)
    blk = run_block(blk, np.zeros(2))[1].block("b")
    kw = {} if prewarp is None else {"prewarp_frequency": 2 * np.pi * prewarp}
    ref = ct.sample_system(ct.ss(A, B, C, D), DT, method="tustin", **kw)
    lA, lB, lC, lD, T = blk.lti()
    assert T == DT
    for got, want in zip((lA, lB, lC, lD), (ref.A, ref.B, ref.C, ref.D)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    omega = 2 * np.pi * np.array([0.5, 2.0, 3.0, 20.0, 40.0])
    np.testing.assert_allclose(response(blk.lti(), omega)[0, 0], ref.frequency_response(omega).complex.ravel(),
                               rtol=1e-10)
    if prewarp is not None:            # exact at the prewarp frequency
        w0 = 2 * np.pi * prewarp
        H = (C @ np.linalg.solve(1j * w0 * np.eye(2) - A, B) + D)[0, 0]
        np.testing.assert_allclose(response(blk.lti(), [w0])[0, 0, 0], H, rtol=1e-10)


def test_state_space_prewarp_above_nyquist_names_the_field():
    blk = StateSpace(*MSD, prewarp=60.0)          # Nyquist at DT = 0.01 s is 50 Hz
    with pytest.raises(ValueError, match="prewarp"):
        blk = run_block(blk, np.zeros(2))[1].block("b")


def test_state_space_lti_needs_the_period():
    blk = StateSpace(*MSD, method="zoh", rate=3)
    with pytest.raises(ValueError, match="period"):
        blk.lti()
    assert blk.lti(dt=DT)[4] == pytest.approx(3 * DT)
    assert StateSpace(*MSD, sample_time=0.02).lti()[4] == pytest.approx(0.02)


def test_state_space_set_param_rediscretizes_without_recompiling():
    A, B, C, D = MSD
    u = np.ones((30, 1))
    _, sim = run_block(StateSpace(A, B, C, D, method="zoh"), u)
    sim.reset()
    A2 = np.array([[0.0, 1.0], [-50.0, -3.0]])
    sim.set_param("b.A", A2)
    y = sim.run(steps=30)["b.y"]
    _, ref, _ = scipy.signal.dlsim(scipy.signal.cont2discrete((A2, B, C, D), DT, method="zoh"), u)
    np.testing.assert_allclose(y, ref.reshape(-1, 1), rtol=1e-10, atol=1e-15)


# -- TransferFunction (continuous) ---------------------------------------------------------------


@pytest.mark.parametrize("method", ["zoh", "bilinear"])
@pytest.mark.parametrize("num, den", [([1.0, 3.0], [1.0, 4.0, 200.0]), ([2.0, 0.5, 1.0], [1.0, 3.0, 2.0]),
                                      ([5.0], [0.5, 1.0]), ([0.0, 0.0, 4.0], [1.0, 2.0, 3.0, 4.0])])
def test_transfer_function_matches_cont2discrete_and_lfilter(method, num, den):
    blk = TransferFunction(num, den, method=method)
    nd, dd, _ = scipy.signal.cont2discrete((np.trim_zeros(num, "f"), den), DT, method=method)
    u = np.random.default_rng(5).normal(size=(80, 2))
    y, _ = run_block(blk, u)
    ref = scipy.signal.lfilter(nd.ravel(), dd, u, axis=0)
    np.testing.assert_allclose(y, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())
    strictly_proper = np.flatnonzero(num)[0] > 0 or len(num) < len(den)
    assert blk.has_feedthrough("u", "y") == (method == "bilinear" or not strictly_proper)


@pytest.mark.parametrize("method, ct_method, prewarp", [("zoh", "zoh", None), ("bilinear", "tustin", None),
                                                       ("bilinear", "tustin", 8.0)])
def test_transfer_function_lti_against_control_sample_system(method, ct_method, prewarp):
    num, den = [1.0, 3.0], [1.0, 4.0, 200.0]
    blk = TransferFunction(num, den, method=method, prewarp=prewarp, width=1)
    blk = run_block(blk, np.zeros(2))[1].block("b")
    kw = {} if prewarp is None else {"prewarp_frequency": 2 * np.pi * prewarp}
    ref = ct.sample_system(ct.tf(num, den), DT, method=ct_method, **kw)
    omega = 2 * np.pi * np.array([0.3, 2.25, 8.0, 30.0])
    np.testing.assert_allclose(response(blk.lti(), omega)[0, 0], ref.frequency_response(omega).complex.ravel(),
                               rtol=1e-9)


def test_transfer_function_zoh_first_order_step_is_exact():
    tau = 0.05
    y, _ = run_block(TransferFunction([1.0], [tau, 1.0], method="zoh"), np.ones(30))
    k = np.arange(30)
    np.testing.assert_allclose(y[:, 0], 1.0 - np.exp(-k * DT / tau), rtol=1e-12, atol=1e-15)


def test_transfer_function_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match=r"den\[0\]"):
        TransferFunction([1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="improper"):
        TransferFunction([1.0, 0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="method"):
        TransferFunction([1.0], [1.0, 1.0], method="foh")
    with pytest.raises(ValueError, match="num"):
        TransferFunction([np.nan], [1.0, 1.0])


def test_state_space_in_a_slower_nested_diagram_is_discretized_at_its_period():
    A, B, C, D = MSD
    u = np.random.default_rng(6).normal(size=(10, 1))
    child = Diagram(4 * DT)
    child.add("src", Playback(u))
    child.add("plant", StateSpace(A, B, C, D, method="zoh"))
    child.connect("src.y", "plant.u")
    child.export_output("y", "plant.y")
    d = Diagram(DT)
    d.add("slow", child)
    sim = compile_padded(d, log=["slow.y"])
    y = sim.run(steps=40)["slow.y"]
    _, ref, _ = scipy.signal.dlsim(scipy.signal.cont2discrete((A, B, C, D), 4 * DT, method="zoh"), u)
    np.testing.assert_allclose(y[::4], ref.reshape(-1, 1), rtol=1e-10, atol=1e-15)
    assert sim.block("slow.plant").lti()[4] == pytest.approx(4 * DT)
    with pytest.raises(ValueError, match="period"):
        d.blocks["slow"].blocks["plant"].lti()      # the user's block is left as it was built


# -- models from python-control and scipy ---------------------------------------------------


def _kernel_run(block, u, dt=DT):
    from palpate.blocks.testing import run_block as run_kernels

    return run_kernels(block, {"u": u}, dt=dt).outputs["y"]


def test_blocks_built_from_models_run_the_raw_matrix_trajectory_bit_for_bit():
    rng = np.random.default_rng(7)
    u2 = rng.normal(size=(200, 2))
    u1 = u2[:, :1]
    A = random_stable(rng, 3)
    B, C, D = rng.normal(size=(3, 2)), rng.normal(size=(2, 3)), rng.normal(size=(2, 2))
    raw = _kernel_run(DiscreteStateSpace(A, B, C, D), u2)
    for model in (ct.ss(A, B, C, D, DT), scipy.signal.dlti(A, B, C, D, dt=DT)):
        np.testing.assert_array_equal(_kernel_run(DiscreteStateSpace(model), u2), raw)
    Ac, Bc, Cc = np.array([[0.0, 1.0], [-4.0, -0.4]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    raw_c = _kernel_run(StateSpace(Ac, Bc, Cc, method="zoh"), u1)
    for model in (ct.ss(Ac, Bc, Cc, 0), scipy.signal.lti(Ac, Bc, Cc, 0)):
        np.testing.assert_array_equal(_kernel_run(StateSpace(model, method="zoh"), u1), raw_c)
    # a discrete TF in powers of z: (z + 0.5) / (z^2 - 1.2 z + 0.5) = (z^-1 + 0.5 z^-2) / (1 - 1.2 z^-1 + 0.5 z^-2)
    raw_tf = _kernel_run(DiscreteTransferFunction([0.0, 1.0, 0.5], [1.0, -1.2, 0.5]), u1)
    for model in (ct.tf([1.0, 0.5], [1.0, -1.2, 0.5], DT), scipy.signal.dlti([1.0, 0.5], [1.0, -1.2, 0.5], dt=DT)):
        np.testing.assert_array_equal(_kernel_run(DiscreteTransferFunction(model), u1), raw_tf)
    np.testing.assert_allclose(raw_tf[:, 0], scipy.signal.dlsim(([1.0, 0.5], [1.0, -1.2, 0.5], DT), u1[:, 0])[1][:, 0],
                               rtol=1e-12, atol=1e-12)
    raw_ctf = _kernel_run(TransferFunction([2.0, 1.0], [1.0, 3.0, 2.0]), u1)
    for model in (ct.tf([2.0, 1.0], [1.0, 3.0, 2.0]), scipy.signal.lti([2.0, 1.0], [1.0, 3.0, 2.0])):
        np.testing.assert_array_equal(_kernel_run(TransferFunction(model), u1), raw_ctf)


def test_a_mimo_transfer_function_goes_to_the_state_space_blocks_only():
    G = ct.tf([[[1.0], [2.0]], [[1.0, 0.0], [1.0]]], [[[1.0, -0.5], [1.0, -0.2]], [[1.0, -0.3], [1.0, 0.1]]], DT)
    block = DiscreteStateSpace(G)
    u = np.random.default_rng(8).normal(size=(100, 2))
    y = np.zeros((100, 2))
    for i in range(2):
        for j in range(2):
            num, den = G.num[i][j], G.den[i][j]
            num = np.concatenate([np.zeros(len(den) - len(num)), num])       # powers of z to z^-1
            y[:, i] += scipy.signal.lfilter(num, den, u[:, j])
    np.testing.assert_allclose(_kernel_run(block, u), y, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="DiscreteTransferFunction sys: a transfer-function block is SISO .* "
                                         "give a MIMO model to DiscreteStateSpace or StateSpace"):
        DiscreteTransferFunction(G)


def test_a_models_period_must_be_the_blocks_and_kinds_must_match():
    d = Diagram(dt=0.005)
    d.add("src", Playback(np.zeros((4, 1))))
    d.add("g", DiscreteTransferFunction(ct.tf([1.0], [1.0, -0.5], DT)))
    d.connect("src.y", "g.u")
    with pytest.raises(DiagramError, match=r"'g'.*model dt must equal the block's period 0.005 s, got dt=0.01"):
        d.compile()
    ok = Diagram(dt=0.005)
    ok.add("src", Playback(np.zeros((4, 1))))
    ok.add("g", DiscreteTransferFunction(ct.tf([1.0], [1.0, -0.5], DT), rate=2))
    ok.connect("src.y", "g.u")
    ok.compile()
    with pytest.raises(ValueError, match="DiscreteStateSpace sys is a continuous-time model; give it to StateSpace"):
        DiscreteStateSpace(ct.ss([[-1.0]], [[1.0]], [[1.0]], 0))
    with pytest.raises(ValueError, match="TransferFunction sys is a discrete-time model"):
        TransferFunction(ct.tf([1.0], [1.0, -0.5], DT))
    with pytest.raises(ValueError, match="improper"):
        DiscreteTransferFunction(ct.tf([1.0, 0.0, 0.0], [1.0, -0.5], DT))
    with pytest.raises(ValueError, match="with a model as the first argument B comes from the model"):
        DiscreteStateSpace(ct.ss([[0.5]], [[1.0]], [[1.0]], 0, DT), B=[[1.0]])
    with pytest.raises(ValueError, match="DiscreteStateSpace needs A, B and C"):
        DiscreteStateSpace([[0.5]])


@pytest.mark.parametrize("block", [
    lambda: StateSpace([[1e3]], [[1.0]], [[1.0]], method="zoh"),
    lambda: TransferFunction([1.0], [1.0, -1e3], method="zoh"),
])
def test_discretizations_that_overflow_are_refused_naming_the_parameters(block):
    d = Diagram(dt=1.0)
    d.add("src", Playback(np.zeros((3, 1))))
    d.add("plant", block())
    d.connect("src.y", "plant.u")
    with pytest.raises(DiagramError, match=r"'plant'.*(A, B, C, D|num, den): the zoh discretization at the block's "
                                           r"period T = 1 s has coefficients that are not finite"):
        d.compile()
