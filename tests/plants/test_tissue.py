"""The Tissue block against closed forms and physical properties.

Probe positions and velocities are played into the block (``Playback`` ->
``Tissue``, one row per tick), or come from a small admittance probe written
here (``Probe``) that closes the loop through the contact force. Each
reference is a closed form of the stated model (``f = -K d`` from where the
contact stuck, Mindlin's isotropic ``k (n n^T + 2/3 (I - n n^T))``, the
breakaway displacement ``mu f_n / k_t`` and the sliding force ``mu f_n``, the
standard linear solid's ``k_e + (k_i - k_e) exp(-t / tau)`` on every axis, the
point-plane distance, a sphere's reach ``sqrt(h (2 r - h))`` into a slot's
walls) or an independent computation (numpy SVD and eigenvalues, scipy's
curve_fit), never the kernel under test.
"""

import numpy as np
import pytest
from numba import njit
from scipy.optimize import curve_fit

from palpate.blocks import Block, Playback
from palpate.diagrams import Diagram
from palpate.plants.cleft import Cleft
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.phantoms import foam_cleft, stiffness_phantom
from palpate.plants.tissue import PROBE_RADIUS, Relaxation, Tissue

from ..kernel_blocks import KernelBlock

MM = 1e-3
DT = 1e-3
AXIS = np.linspace(-0.02, 0.02, 5)


def flat(k=1000.0, z0=0.0):
    """A flat surface at z0 and a uniform scalar (or 3x3) stiffness."""
    return HeightMap(AXIS, AXIS, np.full((5, 5), z0)), StiffnessMap.uniform(AXIS, AXIS, k)


R_S = 2.0 / 3.0  # Mindlin: k_t / k_n = 2 (1 - nu) / (2 - nu) at nu = 0.5


def plane(a, b, c, k=1000.0):
    """The plane z = a x + b y + c (the bicubic interpolation reproduces it exactly)."""
    return HeightMap.from_function(lambda x, y: a * x + b * y + c, AXIS, AXIS), StiffnessMap.uniform(AXIS, AXIS, k)


def play(tissue, positions, velocities=None, dt=DT):
    """Play rows of probe positions (and velocities, default 0) into ``tissue``; the results."""
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    velocities = np.zeros_like(positions) if velocities is None else np.broadcast_to(
        np.atleast_2d(np.asarray(velocities, dtype=float)), positions.shape)
    d = Diagram(dt)
    d.add("pos", Playback(positions))
    d.add("vel", Playback(np.array(velocities)))
    d.add("tissue", tissue)
    d.connect("pos.y", "tissue.p")
    d.connect("vel.y", "tissue.v")
    sim = d.compile()
    return sim.run(steps=len(positions))


# -- an admittance probe closing the loop through the contact force -----------------


@njit(cache=True)
def _probe_output(k, x, u, p, y):
    for i in range(6):
        y[i] = x[i]


@njit(cache=True)
def _probe_update(k, x, u, p):
    # v = velocity + gain * (push + f_tissue) per axis, then p += T v (p[9] = T)
    for i in range(3):
        v = p[i] + p[3 + i] * (p[6 + i] + u[i])
        x[3 + i] = v
        x[i] += p[9] * v


class Probe(Block):
    """Admittance-controlled probe: ``v = velocity + gain (push + f)``, ``p[k+1] = p[k] + T v``.

    Input ``f`` (3, N): the contact force on the probe. Outputs ``p`` (3, m) and
    ``v`` (3, m/s), from the state (no feedthrough). ``gain`` in m/(N s) per
    axis (0 holds the axis at ``velocity``), ``push`` the applied force (N).
    """

    output = staticmethod(_probe_output)
    update = staticmethod(_probe_update)

    def __init__(self, start, velocity=(0, 0, 0), gain=(0, 0, 0), push=(0, 0, 0), **kw):
        super().__init__(**kw)
        self.declare_param("velocity", np.asarray(velocity, dtype=float))
        self.declare_param("gain", np.asarray(gain, dtype=float))
        self.declare_param("push", np.asarray(push, dtype=float))
        self.declare_input("f", 3)
        self.declare_output("pv", 6)
        self.declare_state("pv", np.r_[np.asarray(start, dtype=float), np.asarray(velocity, dtype=float)])
        self.declare_no_feedthrough()

    def pack_params(self, values, dt):
        return np.concatenate([values["velocity"], values["gain"], values["push"], [dt * self.rate]])


@njit(cache=True)
def _split_output(k, x, u, p, y):
    for i in range(6):
        y[i] = u[i]


class Split(KernelBlock):
    """``pv`` (6) -> ``p`` (3), ``v`` (3)."""

    output = staticmethod(_split_output)
    INPUTS = {"pv": 6}
    OUTPUTS = {"p": 3, "v": 3}


def closed_loop(tissue, probe, steps, dt=DT):
    d = Diagram(dt)
    d.add("probe", probe)
    d.add("split", Split())
    d.add("tissue", tissue)
    d.connect("probe.pv", "split.pv")
    d.connect("split.p", "tissue.p")
    d.connect("split.v", "tissue.v")
    d.connect("tissue.f", "probe.f")
    return d.compile().run(steps=steps)


def isotropic(k, n=(0.0, 0.0, 1.0)):
    """Mindlin's isotropic contact tensor k (n n^T + 2/3 (I - n n^T))."""
    n = np.asarray(n, dtype=float)
    nn = np.outer(n, n)
    return k * (nn + R_S * (np.eye(3) - nn))


LIFT = np.array([0.0, 0.0, 5 * MM])  # well above every surface here: out of contact, every contact lets go


def fresh(rows):
    """Interleave a lift above the surface before each row: every row is a first touch."""
    out = []
    for r in np.atleast_2d(rows):
        out += [LIFT, r]
    return np.array(out)


# -- static indentation and the 3-D elastic response -------------------------------------------


def test_static_indentation_force_is_stiffness_times_penetration():
    surface, stiffness = flat(k=800.0, z0=1 * MM)
    depths = np.array([0.1, 0.5, 1.0, 2.0]) * MM
    res = play(Tissue(surface, stiffness, damping=5.0), np.c_[np.zeros(4), np.zeros(4), 1 * MM - depths])
    np.testing.assert_allclose(res["tissue.f"], np.c_[np.zeros((4, 2)), 800.0 * depths], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["tissue.penetration"][:, 0], depths, rtol=1e-12)
    np.testing.assert_allclose(res["tissue.height"][:, 0], 1 * MM)
    np.testing.assert_array_equal(res["tissue.in_contact"][:, 0], 1.0)
    np.testing.assert_allclose(res["tissue.stiffness"], np.tile(isotropic(800.0).ravel(), (4, 1)), atol=1e-9)


@pytest.mark.parametrize("law", ["kelvin-voigt", "hunt-crossley"])
def test_force_controlled_probe_settles_at_penetration_force_over_stiffness(law):
    surface, stiffness = flat(k=1500.0)
    push = 0.3
    probe = Probe(start=(0, 0, 1 * MM), gain=(0, 0, 0.05), push=(0, 0, -push))
    res = closed_loop(Tissue(surface, stiffness, damping=5.0 if law == "kelvin-voigt" else 5000.0, contact=law),
                      probe, steps=1500)
    d = res["tissue.penetration"][-1, 0]
    assert d == pytest.approx(push / 1500.0, rel=1e-2)
    assert res["tissue.f"][-1, 2] == pytest.approx(push, rel=1e-2)


def test_stiffer_region_gives_smaller_penetration_at_the_same_force():
    phantom = stiffness_phantom()
    hard_xy, soft_xy = (8 * MM, 2 * MM), (8 * MM, 14 * MM)
    assert phantom.is_hard(*hard_xy) and not phantom.is_hard(*soft_xy)
    push = 0.5
    depth = {}
    for name, (x, y) in (("hard", hard_xy), ("soft", soft_xy)):
        probe = Probe(start=(x, y, 0.5 * MM), gain=(0, 0, 0.02), push=(0, 0, -push))
        res = closed_loop(Tissue(phantom.surface, phantom.stiffness, damping=2.0), probe, steps=2000)
        depth[name] = res["tissue.penetration"][-1, 0]
        k_true = phantom.hard_stiffness if name == "hard" else phantom.soft_stiffness
        assert depth[name] == pytest.approx(push / k_true, rel=1e-2)
        assert res["tissue.stiffness"][-1, 8] == pytest.approx(k_true, rel=1e-9)
    assert depth["hard"] < depth["soft"]
    assert depth["soft"] / depth["hard"] == pytest.approx(phantom.stiffness_ratio, rel=1e-2)


def test_small_displacements_from_the_stuck_point_give_minus_K_d_on_each_axis():
    # scalar map: isotropic with Mindlin's shear ratio; the contact stuck where it first touched
    k, depth, eps = 1000.0, 1 * MM, 20e-6
    surface, stiffness = flat(k=k)
    anchor = np.array([2 * MM, -1 * MM, 0.0])
    rows = [anchor + [0, 0, -depth]]
    for axis in range(3):
        for sign in (1.0, -1.0, 0.5):
            rows.append(anchor + [0, 0, -depth] + sign * eps * np.eye(3)[axis])
    rows = np.array(rows)
    res = play(Tissue(surface, stiffness, damping=0.0, friction=1.0), rows)
    K = isotropic(k)
    expected = -(rows - anchor) @ K.T
    f = res["tissue.f"]
    assert np.all(res["tissue.sliding"][:, 0] == 0.0)
    assert np.max(np.abs(f - expected)) <= 0.01 * np.max(np.abs(expected))  # the 1 %
    np.testing.assert_allclose(f, expected, rtol=1e-9, atol=1e-12)  # and in fact exactly
    # per axis the force change over the displacement is the axis's stiffness: k_t, k_t, k_n
    for axis, k_axis in enumerate((R_S * k, R_S * k, k)):
        i = 1 + 3 * axis
        assert -(f[i, axis] - f[0, axis]) / eps == pytest.approx(k_axis, rel=1e-9)


@pytest.mark.parametrize("slopes", [(0.0, 0.0), (0.3, -0.2)])
def test_an_off_diagonal_tensor_is_honoured_exactly(slopes):
    a, b = slopes
    n = np.array([-a, -b, 1.0]) / np.sqrt(1 + a * a + b * b)
    rng = np.random.default_rng(7)
    A = rng.normal(0.0, 12.0, (3, 3))
    K = A @ A.T + np.diag([400.0, 550.0, 900.0])  # SPD with off-diagonal entries of tens of N/m
    assert np.min(np.abs(K[np.triu_indices(3, 1)])) > 5.0
    surface = HeightMap.from_function(lambda x, y: a * x + b * y, AXIS, AXIS)
    tissue = Tissue(surface, StiffnessMap.uniform(AXIS, AXIS, K), damping=0.0, friction=1.0)
    q = np.array([1 * MM, 2 * MM, a * 1 * MM + b * 2 * MM])  # on the plane: where the contact sticks
    start = q - 1 * MM * n
    moves = rng.normal(0.0, 30e-6, (12, 3))
    rows = np.vstack([start, start + moves])
    res = play(tissue, rows)
    expected = -(rows - q) @ K.T
    assert np.all(res["tissue.sliding"][:, 0] == 0.0)
    f = res["tissue.f"]
    assert np.max(np.abs(f - expected)) <= 0.01 * np.max(np.abs(expected))
    np.testing.assert_allclose(f, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res["tissue.stiffness"][-1], K.ravel(), rtol=1e-12)
    # the first touch presses straight in: f = delta K n, not along n unless n is an eigenvector of K
    np.testing.assert_allclose(f[0], 1 * MM * K @ n, rtol=1e-9)


def test_damping_is_proportional_to_the_stiffness_on_every_axis():
    k, c = 1200.0, 3.0
    surface, stiffness = flat(k=k)
    v = np.array([2e-3, -1e-3, -4e-3])
    rows = np.array([[0.0, 0.0, -0.5 * MM], [0.0, 0.0, -0.5 * MM]])
    res = play(Tissue(surface, stiffness, damping=c, friction=1.0), rows, [[0, 0, 0], v])
    K = isotropic(k)
    np.testing.assert_allclose(res["tissue.f"][1], -K @ (rows[1] - [0, 0, 0]) - (c / k) * K @ v, rtol=1e-9)


# -- slopes and contact ------------------------------------------------------------------


def test_on_a_sloped_plane_a_first_touch_pushes_along_its_normal():
    a, b, c = 0.5, -0.25, 0.2 * MM
    surface, stiffness = plane(a, b, c, k=600.0)
    n = np.array([-a, -b, 1.0]) / np.sqrt(1 + a * a + b * b)
    rng = np.random.default_rng(1)
    xy = rng.uniform(-8 * MM, 8 * MM, (20, 2))
    z = a * xy[:, 0] + b * xy[:, 1] + c - rng.uniform(0.05, 2.0, 20) * MM
    exact_depth = (a * xy[:, 0] + b * xy[:, 1] + c - z) / np.sqrt(1 + a * a + b * b)  # point-plane distance
    speed = rng.uniform(0, 5 * MM, 20)
    res = play(Tissue(surface, stiffness, damping=3.0, friction=0.3), fresh(np.c_[xy, z]),
               np.repeat(-speed[:, None] * n, 2, axis=0))  # moving along -n: pressing, not sliding
    f = res["tissue.f"][1::2]
    np.testing.assert_allclose(res["tissue.penetration"][1::2, 0], exact_depth, rtol=1e-10)
    along = f @ n
    np.testing.assert_allclose(f, along[:, None] * n, atol=1e-12)
    np.testing.assert_allclose(along, 600.0 * exact_depth + 3.0 * speed, rtol=1e-10)


def test_no_force_and_no_friction_out_of_contact():
    surface, stiffness = plane(0.3, 0.1, 0.0)
    rng = np.random.default_rng(2)
    xy = rng.uniform(-5 * MM, 5 * MM, (10, 2))
    p = np.c_[xy, 0.3 * xy[:, 0] + 0.1 * xy[:, 1] + rng.uniform(0.01, 3, 10) * MM]
    v = rng.normal(0, 0.02, (10, 3))
    res = play(Tissue(surface, stiffness, friction=0.3, relaxation=(220, 150, 0.5), mass=0.1), p, v)
    np.testing.assert_array_equal(res["tissue.f"], 0.0)
    np.testing.assert_array_equal(res["tissue.penetration"], 0.0)
    np.testing.assert_array_equal(res["tissue.in_contact"], 0.0)


def test_tissue_never_pulls_the_probe():
    surface, stiffness = flat(k=1000.0)
    # withdrawing fast from 0.1 mm: k d + c d_dot = 0.1 - 2 * 0.2 < 0
    res = play(Tissue(surface, stiffness, damping=2.0), [0, 0, -0.1 * MM], [0.0, 0.0, 0.2])
    np.testing.assert_array_equal(res["tissue.f"], 0.0)
    assert res["tissue.in_contact"][0, 0] == 1.0


# -- stick-slip friction ------------------------------------------------------------------------------


def test_it_sticks_below_mu_fn_and_slides_above_at_mu_fn_with_hysteresis():
    k, mu, depth = 1000.0, 0.2, 1 * MM
    surface, stiffness = flat(k=k)
    k_t, f_n = R_S * k, k * depth
    breakaway = mu * f_n / k_t  # 0.3 mm
    out = np.arange(0, 101) * 0.01 * MM  # 0 .. 1 mm
    back = 1 * MM - np.arange(1, 51) * 0.01 * MM  # and back to 0.5 mm
    x = np.r_[out, back]
    res = play(Tissue(surface, stiffness, damping=0.0, friction=mu), np.c_[x, np.zeros_like(x), np.full_like(x, -depth)])
    fx, fz, sliding = res["tissue.f"][:, 0], res["tissue.f"][:, 2], res["tissue.sliding"][:, 0]
    np.testing.assert_allclose(fz, f_n, rtol=1e-12)
    stick = out < breakaway - 1e-12
    n_out = out.size
    np.testing.assert_allclose(fx[:n_out][stick], -k_t * out[stick], rtol=1e-9, atol=1e-15)
    assert np.all(sliding[:n_out][stick] == 0.0)
    slide = out > breakaway + 1e-12
    np.testing.assert_allclose(fx[:n_out][slide], -mu * f_n, rtol=1e-12)  # the sliding force is mu f_n
    assert np.all(sliding[:n_out][slide] == 1.0)
    assert np.all(np.abs(fx) <= mu * f_n * (1 + 1e-12))
    # reversing: it sticks again at once and unloads elastically from the slid-to anchor x - breakaway
    travelled_back = 1 * MM - back
    np.testing.assert_allclose(fx[n_out:], -mu * f_n + k_t * travelled_back, rtol=1e-9, atol=1e-12)
    assert np.all(sliding[n_out:] == 0.0)


def test_the_sliding_force_opposes_the_motion_in_every_direction_with_magnitude_mu_fn():
    surface, stiffness = flat(k=1000.0)
    mu, step = 0.2, 0.02 * MM
    rows, vel = [], []
    for angle in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        u = np.array([np.cos(angle), np.sin(angle), 0.0])
        path = [np.array([0, 0, -1 * MM]) + i * step * u for i in range(60)]  # 1.2 mm, beyond breakaway
        rows += [LIFT] + path
        vel += [np.zeros(3)] + [step / DT * u] * len(path)
    res = play(Tissue(surface, stiffness, friction=mu), np.array(rows), np.array(vel))
    f = res["tissue.f"][60::61]  # the last row of each direction
    directions = np.array(vel)[60::61]
    np.testing.assert_allclose(f[:, 2], 1.0, rtol=1e-12)
    unit = directions[:, :2] / np.linalg.norm(directions[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(f[:, :2], -mu * 1.0 * unit, rtol=1e-9, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", f, directions) < 0)


def test_the_sliding_force_scales_with_the_normal_force():
    surface, stiffness = flat(k=1000.0)
    x = np.arange(0, 80) * 0.02 * MM
    rows = np.r_[np.c_[x, np.zeros(80), np.full(80, -0.5 * MM)], [LIFT], np.c_[x, np.zeros(80), np.full(80, -1.5 * MM)]]
    res = play(Tissue(surface, stiffness, damping=0.0, friction=0.15), rows)
    f = res["tissue.f"]
    first, second = f[79], f[-1]
    assert abs(second[0]) / abs(first[0]) == pytest.approx(second[2] / first[2], rel=1e-9)
    np.testing.assert_allclose([first[0], second[0]], [-0.15 * first[2], -0.15 * second[2]], rtol=1e-12)


def test_friction_on_a_slope_is_tangent_to_it_with_magnitude_mu_fn():
    a, b = 0.4, 0.2
    surface, stiffness = plane(a, b, 0.0, k=500.0)
    n = np.array([-a, -b, 1.0]) / np.sqrt(1 + a * a + b * b)
    u = np.cross(n, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)  # a tangent direction of the plane
    start = np.array([0.0, 0.0, 0.0]) - 1 * MM * n
    rows = np.array([start + i * 0.02 * MM * u for i in range(80)])
    res = play(Tissue(surface, stiffness, damping=0.0, friction=0.25), rows)
    f = res["tissue.f"][-1]
    normal = 500.0 * 1 * MM
    np.testing.assert_allclose(f, normal * n - 0.25 * normal * u, rtol=1e-9, atol=1e-12)
    assert res["tissue.sliding"][-1, 0] == 1.0


# -- stress relaxation ------------------------------------------------------------------------


def foam_block(rate=1, **kw):
    foam = foam_cleft()
    kw.setdefault("damping", 0.0)
    return foam, Tissue(foam.surface, foam.stiffness, relaxation=(
        foam.instantaneous_stiffness, foam.equilibrium_stiffness, foam.relaxation_time), rate=rate, **kw)


@pytest.mark.parametrize("rate", [1, 4])
def test_relaxation_step_matches_0p22_to_0p15_newton_with_half_second_time_constant(rate):
    _, tissue = foam_block(rate=rate)
    steps = 3000
    res = play(tissue, np.tile([20 * MM, 10 * MM, -1 * MM], (steps, 1)))  # 1 mm step at t = 0, far from the cut
    t, f = res.t, res["tissue.f"][:, 2]
    held = (np.arange(steps) // rate) * rate * DT  # the time of the block tick whose output is held
    closed_form = 0.15 + 0.07 * np.exp(-held / 0.5)
    np.testing.assert_allclose(f, closed_form, rtol=1e-9)
    for when in (0.0, 0.1, 0.5, 1.0, 2.0):
        i = int(round(when / DT))
        assert f[i] == pytest.approx(0.15 + 0.07 * np.exp(-when / 0.5), rel=1e-2)
    (f0, f_inf, tau), _ = curve_fit(lambda t, a, b, c: b + (a - b) * np.exp(-t / c), t, f, p0=(0.2, 0.1, 0.3))
    assert f0 == pytest.approx(0.22, rel=1e-2)
    assert f_inf == pytest.approx(0.15, rel=1e-2)
    assert tau == pytest.approx(0.5, rel=1e-2)
    np.testing.assert_allclose(Relaxation(220, 150, 0.5).force(t[::rate], 1 * MM), f[::rate], rtol=1e-9)


def test_relaxation_acts_on_the_tangential_axes_with_the_same_step_response():
    # pressed 1 mm and held until relaxed, then a tangential step s0 along (x + y) / sqrt 2: the
    # tangential force is the shear ratio times the SLS step response, relaxing with tau = 0.5 s
    _, tissue = foam_block(friction=1.0)
    base = np.array([20 * MM, 10 * MM, -1 * MM])
    step = 0.1 * MM * np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    hold, after = 4000, 2500
    res = play(tissue, np.r_[np.tile(base, (hold, 1)), np.tile(base + step, (after, 1))])
    f = res["tissue.f"][hold:]
    t = np.arange(after) * DT
    expected = -R_S * Relaxation(220, 150, 0.5).force(t, 1.0)[:, None] * step
    np.testing.assert_allclose(f[:, :2], expected[:, :2], rtol=1e-9)
    assert np.all(res["tissue.sliding"][:, 0] == 0.0)
    (f0, f_inf, tau), _ = curve_fit(lambda t, a, b, c: b + (a - b) * np.exp(-t / c), t,
                                    -f[:, 0] / (R_S * step[0]), p0=(200.0, 100.0, 0.3))
    assert (f0, f_inf, tau) == pytest.approx((220.0, 150.0, 0.5), rel=1e-2)
    # and the relaxed normal force, 0.15 N, is untouched by the tangential step
    np.testing.assert_allclose(f[:, 2], 0.15 + 0.07 * np.exp(-(hold + np.arange(after)) * DT / 0.5), rtol=1e-9)


def test_relaxation_recovers_out_of_contact_with_the_same_time_constant():
    _, tissue = foam_block()
    down, up = [20 * MM, 10 * MM, -1 * MM], [20 * MM, 10 * MM, 1 * MM]
    t1, t2 = 1000, 400  # 1 s pressed, 0.4 s lifted, then pressed again
    res = play(tissue, [down] * t1 + [up] * t2 + [down] * 5)
    f = res["tissue.f"][:, 2]
    a = np.exp(-DT / 0.5)
    e = 1 * MM * (1 - a ** t1) * a ** t2  # dashpot displacement at re-contact
    rho = 220 / 150 - 1
    assert f[t1 + t2] == pytest.approx(150 * (1 * MM + rho * (1 * MM - e)), rel=1e-9)
    np.testing.assert_array_equal(f[t1:t1 + t2], 0.0)
    assert 0.15 < f[t1 + t2] < 0.22


# -- mass and Hunt-Crossley -------------------------------------------------------------------


def test_apparent_mass_adds_mass_times_normal_acceleration():
    surface, stiffness = flat(k=1000.0)
    dv = -0.02  # m/s velocity change in one tick: 20 m/s^2 downward, i.e. d_ddot = +20
    v = [[0, 0, 0], [0, 0, dv], [0, 0, dv]]
    res = play(Tissue(surface, stiffness, damping=1.5, mass=0.05), [[0, 0, -1 * MM]] * 3, v)
    f = res["tissue.f"][:, 2]
    assert f[0] == pytest.approx(1.0, rel=1e-12)
    assert f[1] == pytest.approx(1.0 + 1.5 * (-dv) + 0.05 * (-dv) / DT, rel=1e-12)
    assert f[2] == pytest.approx(1.0 + 1.5 * (-dv), rel=1e-12)


def test_hunt_crossley_force_is_continuous_at_contact_onset_and_kelvin_voigt_jumps():
    surface, stiffness = flat(k=2000.0)
    speed = 0.02
    onsets = {}
    for law, damping in (("hunt-crossley", 2000.0), ("kelvin-voigt", 2.0)):
        probe = Probe(start=(0, 0, 0.5 * MM + 0.3 * speed * DT), velocity=(0, 0, -speed))
        res = closed_loop(Tissue(surface, stiffness, damping=damping, contact=law), probe, steps=60)
        f = res["tissue.f"][:, 2]
        first = int(np.argmax(res["tissue.in_contact"][:, 0]))
        d_first = res["tissue.penetration"][first, 0]
        assert 0 < d_first <= speed * DT
        onsets[law] = (f, first, d_first)
    f, first, d_first = onsets["hunt-crossley"]
    assert f[first] == pytest.approx((2000.0 + 2000.0 * speed) * d_first, rel=1e-9)
    assert np.max(np.abs(np.diff(f))) <= 1.01 * (2000.0 + 2000.0 * speed) * speed * DT
    f_kv, first_kv, _ = onsets["kelvin-voigt"]
    assert f_kv[first_kv] >= 2.0 * speed  # the c d_dot jump


# -- clefts: slots whose walls are tissue ----------------------------------------------------------


K_WALL, GAP = 150.0, 1 * MM  # half the 2 mm opening


def straight_slot(friction=0.3, width=2 * GAP):
    x = np.linspace(-0.03, 0.03, 13)
    surface = HeightMap(x, x, np.zeros((13, 13)))
    cut = Cleft([[-20 * MM, 0.0], [20 * MM, 0.0]], width, K_WALL, friction=friction)
    return Tissue(surface, StiffnessMap.uniform(x, x, 150.0), damping=0.0, clefts=cut)


def reach(h, r=PROBE_RADIUS):
    return np.sqrt(h * (2 * r - h))  # the sphere's half-width at the surface level, tip h deep (h < r)


def test_inside_a_groove_the_probe_feels_wall_forces_that_grow_with_penetration():
    h = 1.5 * MM
    a = reach(h)
    s = np.array([-1.5, -1.0, -0.5, 0.0, 0.3, 0.8, 1.2, 1.6, 2.0, 2.5, 3.2]) * MM  # lateral offsets
    assert np.all(np.abs(s) < a + GAP)  # the sphere overlaps the slot at all of them
    res = play(straight_slot(), fresh(np.c_[np.full_like(s, 5 * MM), s, np.full_like(s, -h)]))
    f = res["tissue.f"][1::2]
    left = np.clip(a + s - GAP, 0, None)  # penetration into the wall at y = +g, which pushes along -y
    right = np.clip(a - s - GAP, 0, None)
    np.testing.assert_allclose(f[:, 1], -K_WALL * left + K_WALL * right, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f[:, [0, 2]], 0.0, atol=1e-12)  # the top surface, 1.5 mm above the tip, is not touched
    both = (left > 0) & (right > 0)
    np.testing.assert_allclose(f[both, 1], -2 * K_WALL * s[both], rtol=1e-9, atol=1e-12)
    assert np.all(np.diff(f[:, 1]) < 0)  # farther into the left wall, harder pushed back
    # one wall only: its force grows with the penetration, and deeper tips reach further into it
    depths = np.array([0.5, 0.8, 1.2, 1.6, 1.9]) * MM
    assert np.all(reach(depths) + GAP > 2.0 * MM) and np.all(reach(depths) - 2.0 * MM - GAP < 0)
    res = play(straight_slot(), fresh(np.c_[np.full(5, 5 * MM), np.full(5, 2.0 * MM), -depths]))
    push = -res["tissue.f"][1::2, 1]
    expected = K_WALL * (reach(depths) + 2.0 * MM - GAP)
    np.testing.assert_allclose(push, expected, rtol=1e-9)
    assert np.all(np.diff(push) > 0)


def test_the_walls_stick_to_the_probe_and_slide_along_the_cleft_at_mu_times_their_normal_forces():
    h, mu = 1.5 * MM, 0.3
    delta = reach(h) - GAP  # each wall's penetration on the centre line
    breakaway = mu * delta / R_S  # k_t = 2/3 k_wall on each wall: mu k_wall delta / k_t
    x = 5 * MM + np.arange(0, 150) * 0.02 * MM
    res = play(straight_slot(mu), np.c_[x, np.zeros_like(x), np.full_like(x, -h)])
    fx = res["tissue.f"][:, 0]
    moved = x - x[0]
    stick = moved < breakaway - 1e-12
    np.testing.assert_allclose(fx[stick], -2 * R_S * K_WALL * moved[stick], rtol=1e-9, atol=1e-15)
    slide = moved > breakaway + 1e-12
    np.testing.assert_allclose(fx[slide], -2 * mu * K_WALL * delta, rtol=1e-9)
    np.testing.assert_allclose(res["tissue.f"][:, 1:], 0.0, atol=1e-12)
    assert res["tissue.sliding"][-1, 0] == 1.0


def test_in_a_slot_the_ground_truth_stiffness_is_the_touching_walls_and_least_along_the_cut():
    foam = foam_cleft()
    xy, t, m, _ = probes_in_foam_cut(foam, spread=0.2)
    h = 2 * MM
    res = play(Tissue(foam.surface, foam.stiffness, clefts=[foam.cleft]), fresh(np.c_[xy, np.full(len(xy), -h)]))
    K = res["tissue.stiffness"][1::2].reshape(-1, 3, 3)
    m3 = np.c_[m, np.zeros(len(m))]
    mm = m3[:, :, None] * m3[:, None, :]
    expected = 2 * foam.cleft.wall_stiffness * (mm + R_S * (np.eye(3) - mm))  # both walls touch
    np.testing.assert_allclose(np.linalg.eigvalsh(K), np.linalg.eigvalsh(expected), rtol=1e-9)
    _, sv, vt = np.linalg.svd(K[:, :2, :2])  # in the plane of the surface
    cos = np.abs(np.einsum("ij,ij->i", vt[:, -1, :], t))
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 2.0
    np.testing.assert_allclose(sv[:, -1] / sv[:, 0], R_S, rtol=1e-9)


def test_out_of_the_slot_the_probe_is_on_the_top_surface():
    h = 1.5 * MM
    a = reach(h)
    rows = np.array([[5 * MM, a + GAP + 0.2 * MM, -h],          # laterally beyond the sphere's overlap
                     [20 * MM + a + 0.5 * MM, 0.0, -h],           # beyond the end by more than a reach
                     [20 * MM + 0.5 * a, 0.0, -h]])               # within a reach of the end: still the walls
    res = play(straight_slot(), fresh(rows))
    f = res["tissue.f"][1::2]
    np.testing.assert_allclose(f[:2], [[0, 0, 150.0 * h], [0, 0, 150.0 * h]], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f[2], 0.0, atol=1e-12)  # centred between the walls: they balance, no top contact


def probes_in_foam_cut(foam, n=40, seed=3, spread=1 / 3):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.05 * foam.length, 0.95 * foam.length, n)
    t = foam.centerline_tangent(x)
    m = np.c_[-t[:, 1], t[:, 0]]
    s = rng.uniform(-spread, spread, n) * foam.cleft.width
    xy = np.c_[x, foam.centerline_y(x)] + s[:, None] * m
    return xy, t, m, s


def test_admittance_controlled_probe_slides_along_the_cleft_and_back_to_its_centre_line():
    foam = foam_cleft()
    start_x = 2 * MM
    offset = 0.8 * MM
    y0 = foam.centerline_y(start_x) + offset / foam.centerline_tangent(start_x)[0]
    probe = Probe(start=(start_x, y0, -1 * MM), gain=(0.02, 0.02, 0.0), push=(0.1, 0.0, 0.0))
    tissue = Tissue(foam.surface, foam.stiffness, friction=0.1, clefts=[foam.cleft])
    # the walls' sliding friction, 2 mu k_wall (a - g) = 0.04 N, takes 40 % of the 0.1 N push
    res = closed_loop(tissue, probe, steps=12000)
    path = res["split.p"][:, :2]
    distance = foam.cleft.distance_to_curve(path)
    assert path[-1, 0] > start_x + 8 * MM  # it travelled along the cut, through its bends
    assert distance[-1] < 0.5 * offset and distance[len(distance) // 4:].max() < offset
    assert np.all(distance < foam.cleft.width / 2)  # never left the cut


# -- validation --------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, field", [
    (dict(damping=-1.0), "damping"),
    (dict(damping=np.nan), "damping"),
    (dict(friction=1.5), "friction"),
    (dict(friction=-0.1), "friction"),
    (dict(shear_ratio=0.0), "shear_ratio"),
    (dict(shear_ratio=1.5), "shear_ratio"),
    (dict(probe_radius=0.0), "probe_radius"),
    (dict(friction_velocity=0.0), "friction_velocity"),
    (dict(mass=-0.1), "mass"),
    (dict(relaxation=(100.0, 150.0, 0.5)), "k_instant"),
    (dict(relaxation=(220.0, 150.0, 0.0)), "tau"),
    (dict(relaxation=(220.0, 150.0, -1.0)), "tau"),
    (dict(relaxation=(220.0, 0.0, 0.5)), "k_equilibrium"),
    (dict(relaxation=(220.0, 150.0)), "relaxation"),
    (dict(contact="hertz"), "contact"),
    (dict(clefts=["not a cleft"]), "clefts[0]"),
])
def test_bad_parameters_raise_value_error_naming_the_field(kwargs, field):
    surface, stiffness = flat()
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        Tissue(surface, stiffness, **kwargs)


def test_friction_velocity_is_deprecated():
    surface, stiffness = flat()
    with pytest.warns(DeprecationWarning, match="friction_velocity"):
        Tissue(surface, stiffness, friction_velocity=1e-3)


def test_bad_maps_raise_value_error_naming_the_field():
    surface, stiffness = flat()
    with pytest.raises(ValueError, match="surface"):
        Tissue(np.zeros((5, 5)), stiffness)
    with pytest.raises(ValueError, match="stiffness"):
        Tissue(surface, 1000.0)


def test_changed_parameters_are_validated_and_take_effect_without_recompiling():
    surface, stiffness = flat(k=1000.0)
    x = np.arange(0, 60) * 0.02 * MM  # 1.2 mm: it slides
    d = Diagram(DT)
    d.add("pos", Playback(np.c_[x, np.zeros(60), np.full(60, -1 * MM)]))
    d.add("vel", Playback(np.zeros((60, 3))))
    d.add("tissue", Tissue(surface, stiffness, friction=0.1))
    d.connect("pos.y", "tissue.p")
    d.connect("vel.y", "tissue.v")
    sim = d.compile()
    assert sim.run(steps=60)["tissue.f"][-1, 0] == pytest.approx(-0.1)
    sim.set_param("tissue.friction", 0.3)
    sim.reset()
    assert sim.run(steps=60)["tissue.f"][-1, 0] == pytest.approx(-0.3)
    with pytest.raises(ValueError, match="friction"):
        sim.set_param("tissue.friction", 2.0)
    with pytest.raises(ValueError, match="k_instant"):
        sim.set_param("tissue.relaxation", [100.0, 150.0, 0.5])
