"""Following a cleft (Algorithm 2): the geometric model and the compiled physical loop.

References: the clefts' exact geometry (a straight line, a circular arc, the
foam's sine, ``Cleft.distance_to_curve``), the chord/sagitta geometry of a step
of length mu_p along a tangent of a circle of radius R, the walls' force law of
``palpate.plants.cleft`` (both walls push back: |f| = 2 k_wall s across the
cleft, so |f| < eps_f means s < eps_f / (2 k_wall)), a sphere's reach
``a = sqrt(h (2 r - h))`` into the walls at tip depth h, Mindlin's shear ratio
2/3, and Coulomb's breakaway displacement ``mu N / k_t = mu (a - g) / (2/3)``
of the walls' stick-slip.
"""

import math

import numpy as np
import pytest

from palpate.diagrams.exploration.cleft import CleftFollower, CleftSettings, follow_cleft, follow_cleft_model
from palpate.plants.cleft import Cleft
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.phantoms import foam_cleft
from palpate.plants.tissue import Tissue

MM = 1e-3
K_WALL = 150.0  # N/m, the foam's
DEPTH = 1.5 * MM
R_S = 2.0 / 3.0  # Mindlin's shear ratio of the walls
RADIUS, GAP = 3.25 * MM, 1.0 * MM  # the probe's radius; half the slots' 2 mm opening


def reach(h):
    return math.sqrt(h * (2 * RADIUS - h)) if h < RADIUS else RADIUS


def breakaway(mu, h):
    """How far the walls hold the probe along the cleft before they slide, m: mu k_w (a - g) / (R_S k_w)."""
    return mu * (reach(h) - GAP) / R_S


def straight_cleft(length=30 * MM, friction=None):
    return Cleft([[0.0, 0.0], [length, 0.0]], width=2 * GAP, wall_stiffness=K_WALL, friction=friction)


def arc_cleft(radius, sweep_deg=150.0, n=600):
    th = np.radians(np.linspace(-90.0, -90.0 + sweep_deg, n))
    pts = np.c_[radius * np.cos(th), radius + radius * np.sin(th)]  # starts at the origin heading +x
    return Cleft(pts, width=2 * GAP, wall_stiffness=K_WALL)


def turn_cleft(angle_deg, leg=8 * MM, spacing=0.05 * MM):
    """Two straight legs meeting at a corner that turns by ``angle_deg``; dense vertices, so the
    tangent (interpolated between vertices by plants.cleft) turns within 0.05 mm of the corner."""
    a = math.radians(angle_deg)
    u = np.linspace(0.0, leg, int(round(leg / spacing)) + 1)
    pts = np.r_[np.c_[u, np.zeros_like(u)], np.c_[leg + u[1:] * math.cos(a), u[1:] * math.sin(a)]]
    return Cleft(pts, width=2 * GAP, wall_stiffness=K_WALL)


def consecutive_cosines(directions):
    d = directions[np.all(np.isfinite(directions), axis=1)]
    return np.einsum("ij,ij->i", d[1:], d[:-1])


# -- the geometric model: Algorithm 2's rules, exact K and wall forces ------------------------------------------------


def test_model_straight_cleft_is_followed_by_the_predictor_alone():
    r = follow_cleft_model(straight_cleft(), [1 * MM, 0.0, -DEPTH], [1.0, 0.2, 0.0], 20 * MM)
    assert r.success and r.reason == "distance"
    assert r.total_corrections == 0
    assert r.max_error < 1e-12
    np.testing.assert_allclose(r.directions[:-1], np.tile([1.0, 0.0, 0.0], (r.n_nodes - 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.diff(r.path[:, 0]), 1 * MM, rtol=1e-9)
    assert r.travelled >= 20 * MM


@pytest.mark.parametrize("radius", [20 * MM, 8 * MM, 3 * MM])
def test_model_arc_error_stays_within_the_chord_and_sagitta_bound(radius):
    s = CleftSettings()
    cleft = arc_cleft(radius)
    r = follow_cleft_model(cleft, [0.0, 0.0, -DEPTH], [1.0, 0.0, 0.0], 0.8 * cleft.length, s)
    assert r.success
    # corrector: it stops only when |f| = 2 k_wall e < eps_f (both walls touch), so every node is within e_c
    e_c = s.eps_f / (2 * K_WALL)
    poly = radius * (1 - math.cos(math.radians(150.0 / 599) / 2))  # the polyline's own chord error
    assert r.max_error <= e_c + poly + 1e-9
    # predictor: from a node at radius R +- e along the tangent of the closest point, a step mu_p
    # lands at radius sqrt((R +- e)^2 + mu_p^2): off the arc by at most e + mu_p^2 / (2 (R - e))
    sagitta = s.mu_p ** 2 / (2 * (radius - e_c))
    pe = r.predicted_error[np.isfinite(r.predicted_error)]
    assert pe.max() <= e_c + sagitta + poly + 1e-9
    assert pe.max() >= 0.5 * s.mu_p ** 2 / (2 * radius)  # and the sagitta is really there
    assert np.all(consecutive_cosines(r.directions) > 0)


def test_model_sign_rule_never_reverses_on_noisy_sines_and_sharp_turns():
    foam = foam_cleft()
    for seed in range(5):
        r = follow_cleft_model(foam.cleft, [0.0, 0.0, -2 * MM], [1.0, 0.0, 0.0], 38 * MM, stiffness_noise=8.0,
                               seed=seed)
        assert r.success
        assert np.all(consecutive_cosines(r.directions) > 0)
    for angle in (30.0, 60.0, 89.0, 120.0, 160.0):
        r = follow_cleft_model(turn_cleft(angle), [1 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 14 * MM)
        assert np.all(consecutive_cosines(r.directions) > 0), angle


def test_model_failure_boundary_of_a_corner():
    # in the geometric model (the walls' tensor at one point): beyond a convex corner the closest point is
    # the corner vertex, whose tangent is the bisector, so a corner is turned in two steps of half its
    # angle and with mu_p = 1 mm even 150 degrees are followed; with mu_p = 2 mm the step past a corner
    # of about 100 degrees or more lands out of the slot and the feature is reported lost.
    # (The physical palpation feels both walls at a corner: there the boundary is 60-90 degrees,
    # measured by benchmarks/bench_cleft.py on the tissue of the time; re-measure before quoting it.)
    for angle, mu_p, followed in ((30.0, 1 * MM, True), (90.0, 1 * MM, True), (150.0, 1 * MM, True),
                                  (60.0, 2 * MM, True), (150.0, 2 * MM, False)):
        cleft = turn_cleft(angle)
        r = follow_cleft_model(cleft, [1 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 14 * MM, mu_p=mu_p)
        reached = np.linalg.norm(r.path[r.followed, :2] - cleft.points[-1], axis=1).min()
        assert (reached < 1.5 * MM) == followed, (angle, mu_p, reached, r.reason)
        assert (r.reason == "distance") == followed
        if followed:
            assert r.max_error < 0.5 * cleft.width


def test_model_corrector_terminates_within_its_bound_and_reduces_the_offset():
    s = CleftSettings()
    cleft = straight_cleft()
    # start 0.8 mm off the centre line (both walls touch within a - g = 1.74 mm of it)
    assert 0.8 * MM < reach(DEPTH) - GAP
    r = follow_cleft_model(cleft, [1 * MM, 0.8 * MM, -DEPTH], [1.0, 0.0, 0.0], 6 * MM, s)
    assert r.success
    assert np.all(r.corrections <= s.max_corrector_steps)
    assert r.corrections[1] > 0
    assert np.all(r.force[1:] <= s.eps_f)
    assert np.all(r.error[1:] <= s.eps_f / (2 * K_WALL) + 1e-12)
    assert r.error[1] < r.predicted_error[0]
    # the bisection bound of the unit tests: ceil(e0 / mu_c) + 2 ceil(log2(k mu_c / eps_f)) + 1, k = 2 k_wall
    bound = math.ceil(0.8 / 0.25) + 2 * math.ceil(math.log2(2 * K_WALL * s.mu_c / s.eps_f)) + 1
    assert r.corrections.max() <= bound


def test_model_cycling_stalls_without_the_remedy_and_progresses_with_it():
    # sticky walls: breakaway mu (a - g) / (2/3) = 0.4 * 1.74 / 0.667 = 1.04 mm > mu_p = 1 mm, so a predictor
    # step only drags them and the corrector pulls the probe back to where they stuck, every cycle
    sticky = straight_cleft(friction=0.4)
    assert breakaway(0.4, DEPTH) > CleftSettings().mu_p
    off = follow_cleft_model(sticky, [1 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 8 * MM, remedy=False, max_nodes=15)
    # the remedy doubles the step while cycling and returns to mu_p after `window` free nodes, so on a long
    # sticky stretch it alternates: three stalled nodes, three 2 mm steps (1 mm progress each), ...
    on = follow_cleft_model(sticky, [1 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 8 * MM, remedy=True, max_nodes=25)
    assert off.reason == "max_nodes" and off.travelled < 0.5 * MM and off.cycling[4:].all()
    assert np.linalg.norm(off.path[-1] - off.path[0]) < 0.5 * MM
    assert on.success and on.travelled >= 8 * MM
    assert on.cycling.any() and np.nanmax(on.step_lengths) > CleftSettings().mu_p
    # with lubricious walls the same cleft is followed without cycling, each step short of mu_p by the breakaway
    wet = follow_cleft_model(straight_cleft(friction=0.05), [1 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 6 * MM)
    assert wet.success and not wet.cycling.any()
    progress = np.diff(wet.path[:, 0])
    lo = CleftSettings().mu_p - breakaway(0.05, DEPTH)
    assert np.all((progress >= lo - 1e-9) & (progress <= lo + CleftSettings().eps_f / (2 * R_S * K_WALL) + 1e-9))


def test_model_start_outside_any_cleft_fails_at_once():
    start = np.array([10 * MM, 5 * MM, -DEPTH])
    r = follow_cleft_model(straight_cleft(), start, [1.0, 0.0, 0.0], 10 * MM)
    assert r.reason == "no_cleft_at_start" and not r.success
    assert r.n_nodes == 1 and r.travelled == 0.0
    np.testing.assert_array_equal(r.path[0], start)
    assert not r.valid.any() and math.isnan(r.max_error)


def test_model_stops_past_the_end_of_the_cleft():
    s = CleftSettings()
    cleft = straight_cleft(10 * MM)
    r = follow_cleft_model(cleft, [1 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 30 * MM, s)
    assert r.reason == "feature_lost"
    # the walls run on for one reach beyond the end; the last node is at most one boosted step past that
    overshoot = r.path[-1, 0] - 10 * MM
    assert reach(DEPTH) <= overshoot <= reach(DEPTH) + s.boost_max * s.mu_p
    assert r.path[r.followed][-1, 0] >= 9 * MM


def test_run_inputs_raise_value_errors_naming_the_field():
    cleft = straight_cleft()
    good = dict(start=[0.0, 0.0, -DEPTH], heading=[1.0, 0.0, 0.0], distance=5 * MM)
    for field, value in (("start", [0.0, 0.0]), ("start", [0.0, np.nan, 0.0]), ("heading", [0.0, 0.0, 1.0]),
                         ("heading", [0.0, 0.0, 0.0]), ("distance", -1.0), ("distance", "far")):
        with pytest.raises(ValueError, match=field):
            follow_cleft_model(cleft, **{**good, field: value})
    for field, value in (("mu_p", 0.0), ("mu_c", -1.0), ("eps_f", np.inf), ("max_corrector_steps", 1.5),
                         ("shrink", 2.0), ("window", 0), ("boost", 1.0), ("plane_normal", (0, 0, 0))):
        with pytest.raises(ValueError, match=field):
            follow_cleft_model(cleft, **good, **{field: value})
    with pytest.raises(ValueError, match="cleft"):
        follow_cleft_model("a cleft", **good)
    with pytest.raises(ValueError, match="release_max"):
        follow_cleft_model(cleft, **good, release_max=-1.0)


# -- the compiled physical loop (reduced sizes) -------------------------------------------------------------------------


def flat_tissue(cleft, friction=0.1):
    gx = np.linspace(-10 * MM, 40 * MM, 101)
    gy = np.linspace(-15 * MM, 15 * MM, 61)
    surface = HeightMap(gx, gy, np.zeros((gy.size, gx.size)))
    return Tissue(surface, StiffnessMap.uniform(gx, gy, K_WALL), friction=friction, clefts=[cleft])


@pytest.fixture(scope="module")
def straight():
    return CleftFollower(flat_tissue(straight_cleft()))


@pytest.fixture(scope="module")
def foam_run():
    foam = foam_cleft(amplitude=2.5 * MM, wavelength=20 * MM, length=12 * MM)
    tissue = Tissue(foam.surface, foam.stiffness, friction=0.1, clefts=[foam.cleft],
                    relaxation=(foam.instantaneous_stiffness, foam.equilibrium_stiffness, foam.relaxation_time))
    follower = CleftFollower(tissue)
    return foam, follower.run([0.0, 0.0, -2 * MM], [1.0, 0.0, 0.0], 10 * MM, seed=3)


def test_physical_straight_cleft_is_followed_on_its_centre_line_in_steps_short_by_the_breakaway(straight):
    r = straight.run([2 * MM, 0.0, -DEPTH], [1.0, 0.0, 0.0], 4 * MM, seed=1)
    s = straight.settings
    assert r.success and r.travelled >= 4 * MM
    # the corrector's rule: |f| < eps_f with both walls pushing back, plus the chain's noise (5e-4 N)
    assert r.max_error < (s.eps_f + 3 * 5.1e-4) / (2 * K_WALL)
    assert np.all(r.directions[r.followed, 0] > 0.99)
    # the walls (friction 0.1) hold the probe for their breakaway: each predictor step gains mu_p minus it,
    # the corrector taking back what they dragged (closed form at the tip depth the release left)
    h = -r.path[0, 2]
    assert DEPTH - s.release_max <= h < DEPTH
    progress = np.diff(r.path[1:, 0])
    expected = s.mu_p - breakaway(0.1, h)
    assert np.all(np.abs(progress - expected) <= s.eps_f / (2 * R_S * K_WALL) + 0.01 * MM)
    assert np.all(r.corrections[2:] >= 1)
    # the stiffness estimate from the sensor data through the RLS: both walls across the cleft,
    # their shear along it (2/3 of it) and vertically, at every node
    sv = r.singular_values[r.followed]
    np.testing.assert_allclose(sv[:, 1], 2 * K_WALL, rtol=0.05)
    np.testing.assert_allclose(sv[:, 2], 2 * R_S * K_WALL, rtol=0.05)
    np.testing.assert_allclose(sv[:, 0], 2 * R_S * K_WALL, rtol=0.05)


@pytest.fixture(scope="module")
def sticky():
    return CleftFollower(flat_tissue(straight_cleft(friction=0.4)))


def test_physical_cycling_stalls_without_the_remedy_and_progresses_with_it(sticky):
    # the walls' own friction: breakaway mu (a - g) / (2/3) at the tip's depth is about 1 mm, the
    # predictor step mu_p: the walls drag along and the corrector returns the probe every cycle
    # (the paper's Fig. 13); a 2 mm step breaks them free. Inserted 2 mm deep: the release after the
    # insertion lifts it by its full 0.5 mm (these walls hold it harder than that).
    start = [2 * MM, 0.0, -2 * MM]
    try:
        sticky.set(remedy=False)
        off = sticky.run(start, [1.0, 0.0, 0.0], 5 * MM, seed=2, max_duration=55.0)
        sticky.set(remedy=True)
        on = sticky.run(start, [1.0, 0.0, 0.0], 5 * MM, seed=2)
    finally:
        sticky.set(remedy=True)
    h = -off.path[0, 2]
    assert h == pytest.approx(1.5 * MM, abs=1e-6)
    assert breakaway(0.4, h) > sticky.settings.mu_p
    assert off.reason == "timeout" and off.n_nodes >= 6
    assert off.travelled < 0.5 * MM and off.cycling[-3:].all()
    assert np.linalg.norm(off.path[-1] - off.path[0]) < 0.5 * MM
    assert on.success and on.travelled >= 5 * MM
    assert on.cycling.any() and np.nanmax(on.step_lengths) >= 2 * MM - 1e-9
    # while stuck the walls stiffen the cleft along it (their shear), but it stays a cleft
    assert np.all(on.singular_values[on.followed, 2] < 0.8 * on.singular_values[on.followed, 1])


def test_physical_start_outside_any_cleft_fails_clearly(straight):
    start = np.array([10 * MM, 6 * MM, -DEPTH])
    r = straight.run(start, [1.0, 0.0, 0.0], 10 * MM, seed=4)
    s, ps = straight.settings, straight.settings.palpation
    assert r.reason == "no_cleft_at_start" and not r.success
    assert r.n_nodes == 1 and r.travelled == 0.0
    # on the top surface the normal force never vanishes: the release lifts the probe its full range
    np.testing.assert_allclose(r.path[0], start + [0.0, 0.0, s.release_max], atol=1e-6)  # within a ramp tick
    assert "predict" not in r.phases  # it never moved along the plane
    # insertion, relax, release, then (1 + retries) settle-and-palpate before giving up: the settings' arithmetic
    expected = (s.lift / ps.approach_speed + s.relax + s.release_max / s.release_speed
                + (1 + s.palpation_retries) * (ps.settle + ps.excite_max))
    assert r.phases["lost"] == pytest.approx(expected, abs=0.01)
    # bulk tissue is isotropic in the plane (Mindlin: 2/3 of the normal stiffness): no least direction
    sv = r.singular_values[0]
    assert sv[1] / sv[0] == pytest.approx(R_S, rel=0.05)
    assert sv[2] / sv[1] > 0.9


def test_reduced_foam_experiment_follows_the_sine_within_the_papers_error(foam_run):
    foam, r = foam_run
    s = r.settings
    assert r.success and r.travelled >= 10 * MM
    assert r.max_error < 1.5 * MM  # the paper's figure
    # tighter, from the corrector's rule: |f| < eps_f plus the chain's noise (5e-4 N) over both walls; the
    # walls relax (SLS): while the arm remembers an earlier offset, a force below eps_f can hide an offset
    # up to k_instant / k_equilibrium times larger
    relax = foam.instantaneous_stiffness / foam.equilibrium_stiffness
    assert r.max_error < relax * (s.eps_f + 3 * 5.1e-4) / (2 * K_WALL)
    assert np.all(consecutive_cosines(r.directions) > 0)
    assert np.all(r.corrections <= s.max_corrector_steps)
    # every node within the foam's path: x increases monotonically along the sine
    assert np.all(np.diff(r.path[:, 0]) > 0)
    # the walls' stress relaxation makes their stiffness at ~1 Hz exceed the relaxed one, across (2 k_w)
    # and vertically (their shear, 2 (2/3) k_w)
    k_eq = foam.equilibrium_stiffness
    assert np.all(r.singular_values[r.followed, 1] > 2 * k_eq)
    assert np.all(r.singular_values[r.followed, 0] > 2 * R_S * k_eq)


def test_follow_cleft_validates_before_compiling():
    tissue = flat_tissue(straight_cleft())
    good = dict(start=[0.0, 0.0, -DEPTH], heading=[1.0, 0.0, 0.0], distance=5 * MM)
    for field, value in (("start", [0.0, 0.0]), ("heading", [0.0, 0.0, 2.0]), ("distance", 0.0)):
        with pytest.raises(ValueError, match=field):
            follow_cleft(tissue, **{**good, field: value})
    for field, value in (("mu_p", -1.0), ("mu_c", 0.0), ("eps_f", -0.01)):
        with pytest.raises(ValueError, match=field):
            follow_cleft(tissue, **good, **{field: value})
    with pytest.raises(ValueError, match="unknown settings"):
        follow_cleft(tissue, **good, mu_q=1.0)
    with pytest.raises(ValueError, match="tissue"):
        follow_cleft("foam", **good)
