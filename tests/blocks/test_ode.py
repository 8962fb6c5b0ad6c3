"""The ODE block against independent references.

References: ``scipy.integrate.solve_ivp`` (DOP853 at rtol 1e-12) on nonlinear
systems, closed forms (quadrature of cos t, the one-step maps of Runge-Kutta
and symplectic Euler on linear systems, the energy of an oscillator),
``StateSpace(..., method="zoh")`` and ``scipy.linalg.expm`` of analytic
Jacobians.
"""

import numpy as np
import pytest
from numba import njit
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from palpate.blocks import ODE, Playback, Sine, StateSpace
from palpate.blocks.ode import ODEError
from palpate.diagrams import Diagram, DiagramError, SimulationError
from palpate.diagrams.analysis import linearize

G, L, C_DAMP, MASS = 9.81, 0.8, 0.3, 0.5


# -- models ------------------------------------------------------------------------------------


@njit
def pendulum(t, x, u, p, dx):
    """Damped pendulum, angle x[0] [rad], rate x[1] [rad/s], torque u[0] [N m]; p = [g, l, c, m]."""
    g, l, c, m = p[0], p[1], p[2], p[3]
    dx[0] = x[1]
    dx[1] = -(g / l) * np.sin(x[0]) - c * x[1] + u[0] / (m * l * l)


def pendulum_ref(x, u=0.0, g=G, l=L, c=C_DAMP, m=MASS):
    return np.array([x[1], -(g / l) * np.sin(x[0]) - c * x[1] + u / (m * l * l)])


def van_der_pol(t, x, u):
    return np.array([x[1], 1.5 * (1.0 - x[0] * x[0]) * x[1] - x[0]])


def reference(f, x0, t):
    sol = solve_ivp(lambda tt, xx: f(xx), (0.0, t[-1]), x0, t_eval=t, rtol=1e-12, atol=1e-12, method="DOP853")
    assert sol.success
    return sol.y.T


def pendulum_diagram(dt, **kw):
    d = Diagram(dt=dt)
    d.add("pend", ODE(pendulum, [1.0, 0.0], inputs=1, params={"g": G, "l": L, "c": C_DAMP, "m": MASS}, **kw))
    d.export_input("torque", "pend.u", width=1)
    return d


def errors_over_substeps(sim, name, ref, counts):
    out = []
    for n in counts:
        sim.reset()
        sim.set_param(f"{name}.substeps", n)
        res = sim.run(steps=ref.shape[0])
        out.append(np.abs(res[f"{name}.y"] - ref).max())
    return np.array(out)


# -- order of accuracy ----------------------------------------------------------------------------


def test_rk4_on_the_pendulum_converges_at_fourth_order():
    dt, steps = 0.1, 60
    sim = pendulum_diagram(dt).compile(progress=False)
    ref = reference(pendulum_ref, [1.0, 0.0], dt * np.arange(steps))
    err = errors_over_substeps(sim, "pend", ref, [4, 8, 16, 32])
    ratios = err[:-1] / err[1:]
    assert np.all((ratios > 13.0) & (ratios < 19.0)), (err, ratios)
    assert err[-1] < 1e-7


def test_rk4_on_van_der_pol_converges_at_fourth_order():
    dt, steps = 0.1, 80
    d = Diagram(dt=dt)
    d.add("vdp", ODE.from_function(van_der_pol, [2.0, 0.0], substeps=4))
    sim = d.compile(progress=False)
    ref = reference(lambda x: van_der_pol(0.0, x, None), [2.0, 0.0], dt * np.arange(steps))
    err = errors_over_substeps(sim, "vdp", ref, [8, 16, 32, 64])
    ratios = err[:-1] / err[1:]
    assert np.all((ratios > 13.0) & (ratios < 19.0)), (err, ratios)


def test_heun_converges_at_second_order():
    dt, steps = 0.1, 60
    sim = pendulum_diagram(dt, method="heun").compile(progress=False)
    ref = reference(pendulum_ref, [1.0, 0.0], dt * np.arange(steps))
    err = errors_over_substeps(sim, "pend", ref, [8, 16, 32, 64])
    ratios = err[:-1] / err[1:]
    assert np.all((ratios > 3.5) & (ratios < 4.5)), (err, ratios)


@njit
def cosine(t, x, u, p, dx):
    dx[0] = np.cos(t)


@pytest.mark.parametrize("rate", [1, 3])
def test_time_in_the_derivative_is_the_time_of_each_stage(rate):
    # x' = cos t, x(0) = 0: x(t) = sin t. RK4 on a quadrature is Simpson's rule (error h^4 / 2880 |x'''''|).
    dt = 0.05
    d = Diagram(dt=dt)
    d.add("q", ODE(cosine, [0.0], substeps=2, rate=rate))
    res = d.compile(progress=False).run(steps=60)
    h = rate * dt / 2
    np.testing.assert_allclose(res["q.y"][:, 0], np.sin(dt * rate * (res.k // rate)), rtol=0, atol=3 * h**4 / 2880)


# -- linear systems: zero-order hold -----------------------------------------------------------------

A_MSD = np.array([[0.0, 1.0], [-40.0, -1.2]])
B_MSD = np.array([[0.0], [2.0]])


@njit
def mass_spring_damper(t, x, u, p, dx):
    dx[0] = x[1]
    dx[1] = -40.0 * x[0] - 1.2 * x[1] + 2.0 * u[0]


def rk4_maps(A, B, h, n):
    """One block period of n RK4 steps on x' = A x + B u, u held: x+ = P x + Q u (closed form)."""
    Z = h * A
    eye = np.eye(A.shape[0])
    P1 = eye + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24
    Q1 = h * (eye + Z / 2 + Z @ Z / 6 + Z @ Z @ Z / 24) @ B
    P, Q = eye, np.zeros_like(B)
    for _ in range(n):
        P, Q = P1 @ P, P1 @ Q + Q1
    return P, Q


def test_linear_ode_equals_zoh_state_space_within_rk4_error():
    dt, substeps, steps = 0.02, 3, 400
    u = np.sin(np.arange(steps) * 0.37)[:, None]
    d = Diagram(dt=dt)
    d.add("u", Playback(u))
    d.add("ode", ODE(mass_spring_damper, [0.1, 0.0], inputs=1, substeps=substeps))
    d.add("zoh", StateSpace(A_MSD, B_MSD, np.eye(2), np.zeros((2, 1)), method="zoh", x0=[0.1, 0.0]))
    d.connect("u.y", "ode.u", "zoh.u")
    res = d.compile(progress=False).run(steps=steps)

    P, Q = rk4_maps(A_MSD, B_MSD, dt / substeps, substeps)
    x, rk4 = np.array([0.1, 0.0]), []
    for k in range(steps):
        rk4.append(x)
        x = P @ x + Q @ u[k]
    rk4 = np.array(rk4)
    np.testing.assert_allclose(res["ode.y"], rk4, rtol=0, atol=1e-13)
    gap = np.abs(rk4 - res["zoh.y"]).max()
    assert 0 < gap < 1e-5
    assert np.abs(res["ode.y"] - res["zoh.y"]).max() <= 1.01 * gap + 1e-13


# -- semi-implicit Euler ---------------------------------------------------------------------------


@njit
def two_oscillators(t, x, u, p, dx):
    """Positions x[0], x[1] [m], velocities x[2], x[3] [m/s]; angular frequencies p[0], p[1] [rad/s]."""
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = -p[0] * p[0] * x[0]
    dx[3] = -p[1] * p[1] * x[1]


def test_semi_implicit_euler_moves_positions_with_the_new_velocities():
    # Per oscillator, one step: v1 = v0 - h w^2 q0, q1 = q0 + h v1 (positions x[:2], velocities x[2:]).
    w, h, steps = np.array([3.0, 50.0]), 0.01, 500
    x0 = np.array([0.2, -0.1, 0.0, 1.5])
    d = Diagram(dt=h)
    d.add("osc", ODE(two_oscillators, x0, params=w, method="semi-implicit-euler", positions=2))
    res = d.compile(progress=False).run(steps=steps)
    expected, x = [], x0.copy()
    for _ in range(steps):
        expected.append(x.copy())
        v = x[2:] - h * w**2 * x[:2]
        x = np.concatenate([x[:2] + h * v, v])
    np.testing.assert_allclose(res["osc.y"], np.array(expected), rtol=1e-12, atol=1e-14)


def test_semi_implicit_euler_keeps_a_stiff_oscillator_bounded_near_its_stability_limit():
    # h w = 1.5: symplectic Euler conserves the modified energy (bounded amplitude); explicit Euler's
    # amplitude grows by sqrt(1 + (h w)^2) per step.
    w, h, steps = np.array([1.0, 1500.0]), 1e-3, 20000
    d = Diagram(dt=h)
    d.add("osc", ODE(two_oscillators, [0.0, 1e-3, 0.0, 0.0], params=w, method="semi-implicit-euler", positions=2))
    q = d.compile(progress=False).run(steps=steps)["osc.y"][:, 1]
    hw = h * w[1]
    bound = 1e-3 / np.sqrt(1.0 - hw**2 / 4.0)
    assert np.abs(q).max() <= bound * (1 + 1e-9)
    assert np.abs(q[-2000:]).max() > 0.9e-3


def test_semi_implicit_euler_converges_at_first_order():
    dt, steps = 0.1, 60
    sim = pendulum_diagram(dt, method="semi-implicit-euler", positions=1).compile(progress=False)
    ref = reference(pendulum_ref, [1.0, 0.0], dt * np.arange(steps))
    err = errors_over_substeps(sim, "pend", ref, [32, 64, 128, 256])
    ratios = err[:-1] / err[1:]
    assert np.all((ratios > 1.8) & (ratios < 2.2)), (err, ratios)


CONTACT_K, CONTACT_C, BALL_M, DROP = 1e5, 20.0, 0.1, 0.01


@njit
def mass_on_end_stop(t, x, u, p, dx):
    """A mass [kg] falling onto a stiff damped end stop at z = 0 (Kelvin-Voigt, pushing only); z [m], v [m/s]."""
    f = 0.0
    if x[0] < 0.0:
        f = -CONTACT_K * x[0] - CONTACT_C * x[1]
        if f < 0.0:
            f = 0.0
    dx[0] = x[1]
    dx[1] = -9.81 + f / BALL_M


def test_semi_implicit_euler_on_a_stiff_end_stop_bounces_loses_energy_and_rests_at_the_static_deflection():
    # Contact frequency sqrt(k / m) = 1000 rad/s; h = 0.25 ms gives h w = 0.25 (explicit Euler would gain energy).
    dt, steps = 1e-3, 3000
    d = Diagram(dt=dt)
    d.add("ball", ODE(mass_on_end_stop, [DROP, 0.0], method="semi-implicit-euler", positions=1, substeps=4))
    z, v = d.compile(progress=False).run(steps=steps)["ball.y"].T
    energy = 0.5 * BALL_M * v**2 + BALL_M * 9.81 * z + 0.5 * CONTACT_K * np.minimum(z, 0.0) ** 2
    assert energy.max() <= BALL_M * 9.81 * DROP * 1.01
    first_landing = np.argmax(z < 0)
    rebound_apex = z[first_landing:first_landing + 200].max()
    assert 0 < rebound_apex < DROP
    np.testing.assert_allclose(z[-100:], -BALL_M * 9.81 / CONTACT_K, rtol=1e-3)


# -- parameters, reset, state ----------------------------------------------------------------------


def test_set_param_changes_the_model_without_recompiling_and_reset_restarts():
    dt, steps = 0.02, 100
    sim = pendulum_diagram(dt, substeps=8).compile(progress=False)
    t = dt * np.arange(steps)
    first = sim.run(steps=steps)["pend.y"]
    np.testing.assert_allclose(first, reference(pendulum_ref, [1.0, 0.0], t), rtol=0, atol=1e-8)
    loop = sim._loop
    sim.reset()
    sim.set_param("pend.l", 2.0)
    sim.set_input("torque", 0.4)
    second = sim.run(steps=steps)["pend.y"]
    assert sim._loop is loop
    expected = reference(lambda x: pendulum_ref(x, u=0.4, l=2.0), [1.0, 0.0], t)
    np.testing.assert_allclose(second, expected, rtol=0, atol=1e-8)
    final = reference(lambda x: pendulum_ref(x, u=0.4, l=2.0), [1.0, 0.0], dt * np.arange(steps + 1))[-1]
    np.testing.assert_allclose(sim.get_state("pend.x"), final, rtol=0, atol=1e-8)
    sim.reset()
    sim.set_param("pend.l", L)
    sim.set_input("torque", 0.0)
    np.testing.assert_array_equal(sim.get_state("pend.x"), [1.0, 0.0])
    np.testing.assert_array_equal(sim.run(steps=steps)["pend.y"], first)


def test_from_function_with_params_and_an_output_function():
    def rhs(t, x, u, p):
        return np.array([x[1], -p[0] * np.sin(x[0]) + u[0]])

    def out(t, x, u, p):
        return np.array([p[1] * np.sin(x[0]), u[0]])

    block = ODE.from_function(rhs, [0.5, 0.0], inputs=1, output=out, params={"w2": 4.0, "length": 2.0},
                              feedthrough=True, substeps=10)
    assert block.has_feedthrough("u", "y")
    dt, steps = 0.05, 50
    d = Diagram(dt=dt)
    d.add("u", Sine(amplitude=0.3, frequency=1.0))
    d.add("pend", block)
    d.connect("u.y", "pend.u")
    res = d.compile(progress=False).run(steps=steps)
    t = dt * np.arange(steps)
    u = 0.3 * np.sin(2 * np.pi * t)
    # zero-order hold: solve each period with the input of its first tick
    x, states = np.array([0.5, 0.0]), []
    for k in range(steps):
        states.append(x)
        sol = solve_ivp(lambda tt, xx: [xx[1], -4.0 * np.sin(xx[0]) + u[k]], (0, dt), x, rtol=1e-12, atol=1e-12,
                        method="DOP853")
        x = sol.y[:, -1]
    states = np.array(states)
    np.testing.assert_allclose(res["pend.y"][:, 0], 2.0 * np.sin(states[:, 0]), rtol=0, atol=1e-8)
    np.testing.assert_allclose(res["pend.y"][:, 1], u, rtol=0, atol=1e-14)


def test_blocks_of_one_function_share_one_kind():
    d = Diagram(dt=0.01)
    for name in ("a", "b"):
        d.add(name, ODE.from_function(van_der_pol, [2.0, 0.0], substeps=2))
    d.add("c", ODE(cosine, [0.0]))
    sim = d.compile(progress=False)
    kinds = {fb.name: fb.kind for fb in sim.layout.blocks}
    assert kinds["a"] == kinds["b"] != kinds["c"]
    res = sim.run(steps=10)
    np.testing.assert_array_equal(res["a.y"], res["b.y"])


# -- linearization --------------------------------------------------------------------------------


def analytic_jacobians(theta):
    A = np.array([[0.0, 1.0], [-(G / L) * np.cos(theta), -C_DAMP]])
    B = np.array([[0.0], [1.0 / (MASS * L * L)]])
    return A, B


@pytest.mark.parametrize("theta", [0.0, 0.3])
def test_linearize_gives_the_discrete_model_of_the_integrated_block(theta):
    dt, substeps = 0.02, 4
    d = pendulum_diagram(dt, substeps=substeps)
    u0 = MASS * G * L * np.sin(theta)
    sys = linearize(d, inputs="pend.u", outputs="pend.y", fd_step=1e-4,
                    operating_point={"pend.x": [theta, 0.0], "torque": u0})
    assert sys.dt == dt and sys.nstates == 2
    A, B = analytic_jacobians(theta)
    M = expm(np.block([[A, B], [np.zeros((1, 3))]]) * dt)
    Ad, Bd = M[:2, :2], M[:2, 2:]
    P, Q = rk4_maps(A, B, dt / substeps, substeps)
    np.testing.assert_allclose(sys.A, P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sys.B, Q, rtol=0, atol=1e-9)
    rk4_error = max(np.abs(P - Ad).max(), np.abs(Q - Bd).max())
    assert rk4_error < 1e-9
    np.testing.assert_allclose(sys.A, Ad, rtol=0, atol=rk4_error + 1e-9)
    np.testing.assert_allclose(sys.B, Bd, rtol=0, atol=rk4_error + 1e-9)
    np.testing.assert_allclose(sys.C, np.eye(2), rtol=0, atol=1e-9)
    np.testing.assert_allclose(sys.D, np.zeros((2, 1)), rtol=0, atol=1e-12)


def test_continuous_jacobians_at_an_operating_point():
    block = ODE(pendulum, [0.0, 0.0], inputs=1, params={"g": G, "l": L, "c": C_DAMP, "m": MASS})
    theta = 0.7
    A, B = block.jacobians([theta, 0.4], [0.2])
    A_ref, B_ref = analytic_jacobians(theta)
    np.testing.assert_allclose(A, A_ref, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(B, B_ref, rtol=1e-8, atol=1e-8)
    A2, B2, C, D = block.jacobians([theta, 0.4], [0.2], params={"l": 2.0}, output=True)
    np.testing.assert_allclose(A2[1, 0], -(G / 2.0) * np.cos(theta), rtol=1e-8)
    np.testing.assert_allclose(C, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(D, np.zeros((2, 1)), atol=1e-12)


# -- bad input ---------------------------------------------------------------------------------


@njit
def writes_three(t, x, u, p, y):
    y[0] = x[0]
    y[1] = x[1]
    y[2] = 1.0


@njit
def writes_one(t, x, u, p, y):
    y[0] = x[0]


@njit
def reads_u(t, x, u, p, y):
    y[0] = x[0] + u[0]


@njit
def writes_x(t, x, u, p, dx):
    x[0] = 0.0
    dx[0] = 1.0
    dx[1] = 1.0


@njit
def blows_up(t, x, u, p, dx):
    dx[0] = 1.0
    dx[1] = np.nan if x[0] > 0.25 else 0.0


def test_output_function_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match=r"ODE 'pendulum' output wrote past the end of y, which has 2 entries"):
        ODE(pendulum, [0.0, 0.0], inputs=1, params=[G, L, C_DAMP, MASS], output=writes_three, outputs=2)
    with pytest.raises(ValueError, match=r"ODE 'pendulum' output left y\[1\] unwritten"):
        ODE(pendulum, [0.0, 0.0], inputs=1, params=[G, L, C_DAMP, MASS], output=writes_one, outputs=2)
    with pytest.raises(ValueError, match=r"ODE 'pendulum' derivative wrote past the end of dx, which has 1 entries"):
        ODE(pendulum, [0.0], inputs=1, params=[G, L, C_DAMP, MASS])
    with pytest.raises(ValueError, match=r"ODE 'writes_x' derivative changed its argument x"):
        ODE(writes_x, [1.0, 0.0])
    with pytest.raises(ValueError, match=r"ODE 'pendulum' output reads u .* pass feedthrough=True"):
        ODE(pendulum, [0.0, 0.0], inputs=1, params=[G, L, C_DAMP, MASS], output=reads_u, outputs=1)


def test_from_function_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match=r"ODE 'van_der_pol' rhs returned 2 values, but x0 has 3 entries"):
        ODE.from_function(van_der_pol, [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"ODE 'van_der_pol' rhs takes 3 arguments, expected \(t, x, u, p\)"):
        ODE.from_function(van_der_pol, [1.0, 0.0], params=[1.0])
    with pytest.raises(ValueError, match=r"ODE 'bad' rhs: calling it .* failed: TypingError"):
        ODE.from_function(lambda t, x, u: x.nosuchattribute, [1.0], label="bad")


def test_a_non_finite_derivative_stops_the_run_naming_the_block_and_the_entry():
    d = Diagram(dt=0.1)
    d.add("plant", ODE(blows_up, [0.0, 0.0], substeps=2))
    sim = d.compile(progress=False)
    with pytest.raises(SimulationError, match=r"ODE 'blows_up': state x\[1\] became nan while integrating from "
                                              r"t = 0.2 s") as info:
        sim.run(steps=10)
    assert isinstance(info.value.__cause__, ODEError)
    np.testing.assert_allclose(sim.get_state("plant.x"), [0.2, 0.0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("kw, match", [
    ({"method": "rk45"}, r"ODE 'pendulum' method must be one of \('rk4', 'heun', 'semi-implicit-euler'\), got 'rk45'"),
    ({"substeps": 0}, r"ODE 'pendulum' substeps must be an integer >= 1, got 0"),
    ({"substeps": 2.5}, r"ODE 'pendulum' substeps must be an integer >= 1, got 2.5"),
    ({"substeps": True}, r"ODE 'pendulum' substeps must be an integer >= 1, got True"),
    ({"x0": [[1.0, 0.0]]}, r"ODE 'pendulum' x0 must be a non-empty 1-D vector, got shape \(1, 2\)"),
    ({"x0": [1.0, np.inf]}, r"ODE 'pendulum' x0 must be finite"),
    ({"x0": [1.0, np.nan]}, r"ODE 'pendulum' x0 must be numbers without NaN, got \[1.0, nan\] \(contains NaN"),
    ({"method": "semi-implicit-euler"}, r"ODE 'pendulum' method 'semi-implicit-euler' needs positions=n_q"),
    ({"method": "semi-implicit-euler", "positions": 2}, r"ODE 'pendulum' positions must be between 1 and 1"),
    ({"positions": 1}, r"ODE 'pendulum' positions applies to method='semi-implicit-euler' only"),
    ({"inputs": -1}, r"ODE 'pendulum' inputs must be an integer >= 0, got -1"),
    ({"params": {"substeps": 1.0}}, r"ODE 'pendulum' params: 'substeps' is the block's own parameter"),
])
def test_bad_arguments_are_refused_naming_the_field(kw, match):
    args = {"x0": [1.0, 0.0], "inputs": 1, "params": [G, L, C_DAMP, MASS], **kw}
    x0 = args.pop("x0")
    with pytest.raises(ValueError, match=match):
        ODE(pendulum, x0, **args)


def test_a_bad_substeps_parameter_is_refused_by_set_param():
    sim = pendulum_diagram(0.02).compile(progress=False)
    with pytest.raises(ValueError, match=r"ODE 'pendulum' substeps must be a positive integer .*got 1.5"):
        sim.set_param("pend.substeps", 1.5)
    with pytest.raises(DiagramError, match=r"block 'pend' has no parameter 'q'"):
        sim.set_param("pend.q", 1.0)


def test_the_documented_five_line_example_runs_and_matches_solve_ivp():
    import textwrap

    doc = ODE.from_function.__doc__
    code = textwrap.dedent(doc[doc.index("::") + 2:]).strip()
    assert len(code.splitlines()) == 6  # five lines and the blank one after the function
    ns = {"np": np, "ODE": ODE, "Diagram": Diagram}
    exec(compile(code, "<ODE.from_function example>", "exec"), ns)
    res = ns["res"]
    ref = reference(lambda x: np.array([x[1], -9.81 * np.sin(x[0])]), [1.0, 0.0], res.t)
    np.testing.assert_allclose(res["pendulum.y"], ref, rtol=0, atol=1e-7)


def test_a_right_hand_side_returning_a_dict_says_so():
    def rhs(t, x, u):
        return {"dx": -x[0]}

    with pytest.raises(ValueError, match=r"ODE 'rhs' rhs must return a tuple of floats or a non-empty 1-D array of "
                                         r"numbers \(one value per entry\), got a dict"):
        ODE.from_function(rhs, [1.0])
