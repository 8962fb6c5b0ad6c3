"""Kernels and blocks of the cleft follower (blocks/cleft_following.py).

References: numpy.linalg.eigh and numpy.linalg.svd (the eigen-solver, the SVD of
K and of K restricted to a plane), plain geometry (projections, a linear wall
f = -k s m, Coulomb's limit mu N on an elastic element), and arithmetic of the
documented rules (sign, bisection, cycling window, multiplier).
"""

import math

import numpy as np
import pytest

from palpate.blocks.paper.cleft_following import (
    RECORD_SIZE,
    CleftMonitor,
    ForceCorrector,
    LeastConstraint,
    TargetRamp,
    _least_constraint_output,
    _monitor_output,
    _monitor_update,
    _ramp_output,
    _ramp_update,
    corrector_step,
    least_constraint,
    monitor_node,
    sym_eig3,
)

MM = 1e-3
Z = np.array([1.0, 0.0, 0.0, 1.0])  # plane normal e_z
FREE = np.zeros(4)


def scratch():
    return np.zeros(9), np.zeros(9), np.zeros(9), np.zeros(3)


def random_symmetric(rng, scale):
    a = rng.normal(size=(3, 3)) * scale
    return a + a.T


# -- the eigen-solver -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["random", "wide range", "diagonal", "repeated", "rank one", "zero"])
def test_sym_eig3_matches_numpy_eigh(kind):
    rng = np.random.default_rng(1)
    w, V, W = np.zeros(3), np.zeros(9), np.zeros(9)
    for trial in range(300):
        if kind == "random":
            A = random_symmetric(rng, 1.0)
        elif kind == "wide range":
            Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            A = Q @ np.diag(10.0 ** rng.uniform(-6, 6, 3) * rng.choice([-1, 1], 3)) @ Q.T
        elif kind == "diagonal":
            A = np.diag(rng.normal(size=3))
        elif kind == "repeated":
            Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            A = Q @ np.diag([2.0, 2.0, -1.0 + trial * 0.01]) @ Q.T
        elif kind == "rank one":
            v = rng.normal(size=3)
            A = np.outer(v, v)
        else:
            A = np.zeros((3, 3))
        sweeps = sym_eig3(A.ravel(), w, V, W)
        ref = np.linalg.eigh(A)[0]
        scale = max(np.max(np.abs(ref)), 1e-300)
        np.testing.assert_allclose(w, ref, rtol=0, atol=1e-13 * scale)
        Vm = V.reshape(3, 3)
        np.testing.assert_allclose(Vm.T @ Vm, np.eye(3), atol=1e-13)
        np.testing.assert_allclose(A @ Vm, Vm * w, atol=1e-12 * scale)
        assert sweeps <= 10
        assert np.all(np.diff(w) >= 0)


def test_sym_eig3_eigenvectors_match_eigh_up_to_sign_for_distinct_eigenvalues():
    rng = np.random.default_rng(2)
    w, V, W = np.zeros(3), np.zeros(9), np.zeros(9)
    for _ in range(200):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        A = Q @ np.diag([1.0, 3.0, 7.0]) @ Q.T
        sym_eig3(A.ravel(), w, V, W)
        ref = np.linalg.eigh(A)[1]
        dots = np.abs(np.einsum("ij,ij->j", V.reshape(3, 3), ref))
        np.testing.assert_allclose(dots, 1.0, atol=1e-12)


# -- least constraint: SVD and the sign rule -----------------------------------------------------------


def test_least_constraint_in_free_space_gives_the_svd_of_K():
    rng = np.random.default_rng(3)
    d, sv = np.zeros(3), np.zeros(3)
    for trial in range(300):
        K = rng.normal(size=(3, 3)) * 100.0  # not symmetric: the SVD, not the eigen-decomposition
        if trial % 2:
            K = K + K.T
        prev = rng.normal(size=3)
        anis, wall = least_constraint(K.ravel(), FREE, prev, d, sv, *scratch())
        _, s_ref, vt = np.linalg.svd(K)
        np.testing.assert_allclose(sv, s_ref, rtol=1e-9, atol=1e-9 * s_ref[0])
        assert abs(abs(d @ vt[-1]) - 1.0) < 1e-9
        assert anis == pytest.approx(s_ref[2] / s_ref[1], rel=1e-8)
        assert wall == pytest.approx(s_ref[1] / s_ref[0], rel=1e-9)


def test_least_constraint_in_a_plane_is_the_svd_of_K_restricted_to_the_plane():
    rng = np.random.default_rng(4)
    d, sv = np.zeros(3), np.zeros(3)
    for _ in range(300):
        K = random_symmetric(rng, 100.0)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        Q = np.linalg.svd(np.eye(3) - np.outer(n, n))[0][:, :2]  # orthonormal basis of the plane
        least_constraint(K.ravel(), np.r_[1.0, n], rng.normal(size=3), d, sv, *scratch())
        _, s_ref, vt = np.linalg.svd(K @ Q)
        np.testing.assert_allclose(sv[1:], s_ref, rtol=1e-7, atol=1e-9 * np.abs(K).max())
        assert sv[0] == pytest.approx(np.linalg.norm(K @ n), rel=1e-12)
        assert abs(d @ n) < 1e-12
        assert abs(abs(d @ (Q @ vt[-1])) - 1.0) < 1e-7


def test_sign_rule_keeps_a_positive_projection_on_the_previous_direction():
    rng = np.random.default_rng(5)
    d, sv = np.zeros(3), np.zeros(3)
    for plane in (FREE, Z):
        for _ in range(500):
            K = random_symmetric(rng, 50.0)
            prev = rng.normal(size=3)
            least_constraint(K.ravel(), plane, prev, d, sv, *scratch())
            assert d @ prev >= 0.0
            assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
            # the other sign is the only alternative, and it would reverse
            assert -d @ prev <= 0.0


def test_sign_rule_never_reverses_along_a_chain_of_rotating_tensors():
    # a cleft whose tangent turns by 80 degrees per node (just below the 90-degree limit)
    d, sv = np.zeros(3), np.zeros(3)
    prev = np.array([1.0, 0.0, 0.0])
    angle = 0.0
    for _ in range(40):
        angle += math.radians(80.0)
        t = np.array([math.cos(angle), math.sin(angle), 0.0])
        m = np.array([-t[1], t[0], 0.0])
        K = 15.0 * np.outer(t, t) + 150.0 * np.outer(m, m) + np.diag([0.0, 0.0, 200.0])
        least_constraint(K.ravel(), Z, prev, d, sv, *scratch())
        assert d @ prev > 0.0
        assert abs(abs(d @ t) - 1.0) < 1e-12
        prev = d.copy()


def test_sign_rule_turning_more_than_90_degrees_per_node_reverses_the_true_direction():
    # the documented failure boundary: a tangent that turns by 100 degrees between two nodes is taken
    # with the sign that keeps d . prev > 0, which is backwards along the new tangent
    d, sv = np.zeros(3), np.zeros(3)
    a = math.radians(100.0)
    t = np.array([math.cos(a), math.sin(a), 0.0])
    m = np.array([-t[1], t[0], 0.0])
    K = 15.0 * np.outer(t, t) + 150.0 * np.outer(m, m) + np.diag([0.0, 0.0, 200.0])
    least_constraint(K.ravel(), Z, np.array([1.0, 0.0, 0.0]), d, sv, *scratch())
    np.testing.assert_allclose(d, -t, atol=1e-12)


def test_least_constraint_flags_non_finite_tensors():
    d, sv = np.zeros(3), np.zeros(3)
    K = np.eye(3).ravel()
    K[4] = np.nan
    anis, wall = least_constraint(K, Z, np.ones(3), d, sv, *scratch())
    assert math.isnan(anis) and math.isnan(wall)
    np.testing.assert_array_equal(d, 0.0)


def test_least_constraint_block_kernel_writes_step_and_the_cleft_test():
    block = LeastConstraint((0, 0, 2.0), anisotropy_max=0.5, wall_ratio_min=0.2)
    p = block.pack_params(block.params, 1e-3)
    t = np.array([0.6, 0.8, 0.0])
    m = np.array([-0.8, 0.6, 0.0])
    cleft = 10.0 * np.outer(t, t) + 150.0 * np.outer(m, m) + np.diag([0, 0, 200.0])
    bulk = np.diag([3.0, 2.0, 200.0])  # tangentially only friction: no wall
    iso = np.diag([150.0, 150.0, 150.0])
    x = np.zeros(30)
    y = np.zeros(12)
    for K, valid in ((cleft, 1.0), (bulk, 0.0), (iso, 0.0)):
        u = np.r_[K.ravel(), -t, 2 * MM]
        _least_constraint_output(0, x, u, p, y)
        assert y[11] == valid
        np.testing.assert_allclose(y[3:6], 2 * MM * y[0:3])
    u = np.r_[cleft.ravel(), -t, 2 * MM]
    _least_constraint_output(0, x, u, p, y)
    np.testing.assert_allclose(y[0:3], -t, atol=1e-12)
    np.testing.assert_allclose(y[6:9], [200.0, 150.0, 10.0], rtol=1e-12)
    assert y[9] == pytest.approx(10 / 150) and y[10] == pytest.approx(150 / 200)


# -- the corrector ----------------------------------------------------------------------------------------


def test_corrector_step_is_along_the_in_plane_force_and_shrinks_on_reversal():
    step, direction = np.zeros(3), np.zeros(3)
    f = np.array([0.03, -0.04, 0.5])  # a 0.5 N normal preload is projected out
    mag, length = corrector_step(f, Z, np.zeros(3), 0.2 * MM, 0.5, step, direction)
    assert mag == pytest.approx(0.05)
    np.testing.assert_allclose(direction, [0.6, -0.8, 0.0])
    assert length == 0.2 * MM
    np.testing.assert_allclose(step, 0.2 * MM * direction)
    # reversed force: half the step
    mag, length = corrector_step(-f, Z, np.array([0.6, -0.8, 0.0]), 0.2 * MM, 0.5, step, direction)
    assert length == pytest.approx(0.1 * MM)
    np.testing.assert_allclose(step, -0.1 * MM * np.array([0.6, -0.8, 0.0]))
    # zero in-plane force: no direction, no step
    mag, length = corrector_step(np.array([0.0, 0.0, 1.0]), Z, np.zeros(3), 0.2 * MM, 0.5, step, direction)
    assert mag == 0.0
    np.testing.assert_array_equal(step, 0.0)
    # free space: nothing projected out
    mag, _ = corrector_step(f, FREE, np.zeros(3), 0.2 * MM, 0.5, step, direction)
    assert mag == pytest.approx(np.linalg.norm(f))


def run_corrector(s0, k, mu_c, eps_f, shrink, max_steps):
    """Algorithm 2's corrector loop on a linear wall f = -k s m (m = e_y), as the state machine runs it."""
    step, direction = np.zeros(3), np.zeros(3)
    s, prev, length, n = s0, np.zeros(3), mu_c, 0
    forces = [abs(k * s)]
    while True:
        mag, length_next = corrector_step(np.array([0.0, -k * s, 0.2]), Z, prev, length, shrink, step, direction)
        if mag <= eps_f or n >= max_steps:
            return s, n, forces
        s += step[1]
        prev, length, n = direction.copy(), length_next, n + 1
        forces.append(abs(k * s))


@pytest.mark.parametrize("s0", [1.0 * MM, -0.83 * MM, 0.3 * MM, 0.05 * MM])
def test_corrector_terminates_within_its_bound_and_reduces_the_force(s0):
    k, mu_c, eps_f = 150.0, 0.25 * MM, 0.01
    s, n, forces = run_corrector(s0, k, mu_c, eps_f, 0.5, max_steps=50)
    # bound: ceil(|s0| / mu_c) steps to cross the centre line, then each reversal halves the
    # step; after j reversals the overshoot is below mu_c / 2^j, so j = ceil(log2(k mu_c / eps_f))
    # reversals suffice, each preceded by at most one step of the same length
    bound = math.ceil(abs(s0) / mu_c) + 2 * math.ceil(math.log2(k * mu_c / eps_f)) + 1
    assert n <= bound
    assert abs(k * s) <= eps_f
    assert abs(k * s) < forces[0] or forces[0] <= eps_f


def test_the_fixed_step_corrector_oscillates_and_is_stopped_by_the_step_bound():
    # the paper's fixed step (shrink = 1) with mu_c > 2 eps_f / k cannot land within eps_f / k
    k, mu_c, eps_f = 150.0, 0.25 * MM, 0.01
    assert mu_c > 2 * eps_f / k
    s, n, _ = run_corrector(0.4 * MM, k, mu_c, eps_f, 1.0, max_steps=12)  # 0.15, -0.1, 0.15, ... mm
    assert n == 12
    assert abs(k * s) > eps_f
    s, n, _ = run_corrector(0.4 * MM, k, mu_c, eps_f, 0.5, max_steps=12)
    assert n < 12 and abs(k * s) <= eps_f


def test_force_corrector_block_kernel_matches_the_function():
    block = ForceCorrector((0, 0, 1), shrink=0.5)
    p = block.pack_params(block.params, 1e-3)
    y = np.zeros(8)
    u = np.r_[[0.0, -0.02, 0.3], [0.0, 1.0, 0.0], 0.2 * MM]
    ForceCorrector.output(0, np.zeros(0), u, p, y)
    np.testing.assert_allclose(y[0:3], [0.0, -0.1 * MM, 0.0])  # step, halved after the reversal
    np.testing.assert_allclose(y[3:6], [0.0, -1.0, 0.0])      # direction
    assert y[6] == pytest.approx(0.02) and y[7] == pytest.approx(0.1 * MM)


# -- cycling detection and the remedy -------------------------------------------------------------------


def feed(nodes, window=3, fraction=0.3, boost=2.0, boost_max=4.0, remedy=1.0, mu_p=1 * MM):
    ring = np.zeros(3 * (window + 1))
    travelled, mult, hold, out = 0.0, 1.0, 0.0, []
    ex = np.array([1.0, 0.0, 0.0])  # the predictor direction that led to each node
    for i, q in enumerate(nodes):
        travelled, prog, cyc, mult, hold = monitor_node(ring, i, window, np.asarray(q, dtype=float), ex,
                                                        travelled, mult, hold, mu_p, fraction, boost, boost_max,
                                                        remedy)
        out.append((travelled, prog, cyc, mult))
    return out


def test_progressing_nodes_are_not_cycling_and_progress_is_along_the_predictor_direction():
    nodes = [[i * 1 * MM, 0.1 * MM * (i % 2), 0.0] for i in range(10)]
    out = feed(nodes)
    assert out[-1][0] == pytest.approx(9 * MM)  # the sideways zigzag does not count
    assert all(math.isnan(o[1]) for o in out[:3])
    for i, (_, prog, cyc, mult) in enumerate(out[3:], start=3):
        assert prog == pytest.approx(np.linalg.norm(np.subtract(nodes[i], nodes[i - 3])))
        assert cyc == 0.0 and mult == 1.0


def test_stalled_nodes_are_cycling_after_the_window_and_the_step_grows_to_its_cap():
    moving = [[i * 1 * MM, 0.0, 0.0] for i in range(4)]
    stalled = [[3 * MM + 0.05 * MM * (j % 2), 0.0, 0.0] for j in range(1, 7)]
    out = feed(moving + stalled)
    cyc = [o[2] for o in out]
    mult = [o[3] for o in out]
    # nodes 4, 5: the window still spans moving nodes (progress 2.05 and 1.0 mm >= 0.9 mm)
    assert cyc[:6] == [0.0] * 6
    assert cyc[6:] == [1.0] * 4
    assert mult[6:] == [2.0, 4.0, 4.0, 4.0]
    # progress again: the multiplier holds for `window` free nodes, then halves, and again
    free = [[3 * MM + 4 * MM * i, 0, 0] for i in range(1, 8)]
    out = feed(moving + stalled + free)
    assert [o[2] for o in out[-7:]] == [0.0] * 7
    assert [o[3] for o in out[-7:]] == [4.0, 4.0, 2.0, 2.0, 2.0, 1.0, 1.0]


def test_back_and_forth_adds_no_progress():
    out = feed([[0.0, 0, 0], [1 * MM, 0, 0], [0.0, 0, 0], [1 * MM, 0, 0], [0.0, 0, 0]])
    assert out[-1][0] == pytest.approx(0.0, abs=1e-18)


def test_without_the_remedy_cycling_is_detected_but_the_step_stays():
    out = feed([[0.0, 0.0, 0.0]] * 8, remedy=0.0)
    assert [o[2] for o in out] == [0.0] * 3 + [1.0] * 5
    assert all(o[3] == 1.0 for o in out)


def test_monitor_block_registers_nodes_and_records_the_palpation():
    block = CleftMonitor(1 * MM, 2.5 * MM, max_nodes=5, window=2)
    p = block.pack_params(block.params, 1e-3)
    x = np.concatenate([np.ravel(v) for v in block.states.values()])
    y = np.zeros(6)
    K = np.arange(9.0)

    def u(n_nodes, node, palpating, valid=1.0):  # direction e_x, step 1 mm
        return np.r_[n_nodes, node, 2.0, 0.004, palpating, K, [1.0, 0, 0], [1 * MM, 0, 0], [3.0, 2.0, 1.0], valid]

    _monitor_update(0, x, u(1, [0, 0, 0], 0.0), p)        # node 0 registered
    _monitor_update(1, x, u(1, [0, 0, 0], 1.0), p)        # palpating node 0
    _monitor_output(2, x, u(1, [0, 0, 0], 0.0), p, y)
    assert y[5] == 1 and y[0] == pytest.approx(1 * MM) and y[2] == 0.0
    for i in range(1, 4):                                   # nodes 1..3, 1 mm apart
        _monitor_update(2 * i, x, u(i + 1, [i * MM, 0, 0], 0.0), p)
        _monitor_update(2 * i + 1, x, u(i + 1, [i * MM, 0, 0], 1.0), p)
    _monitor_output(10, x, u(4, [3 * MM, 0, 0], 0.0), p, y)
    assert y[1] == pytest.approx(3 * MM) and y[2] == 1.0  # travelled 3 mm >= 2.5 mm: done
    rec = block.records({"header": x[:8], "table": x[8 + 9:]})
    assert rec["node"].shape == (4, 3)
    np.testing.assert_allclose(rec["node"][:, 0], [0, 1 * MM, 2 * MM, 3 * MM])
    np.testing.assert_allclose(rec["K"][0], K)
    assert np.all(rec["palpated"] == 1.0) and np.all(rec["corrections"] == 2.0)
    np.testing.assert_allclose(rec["travelled"][:, 0], [0, 1 * MM, 2 * MM, 3 * MM])


# -- the ramp and the stick-slip element ----------------------------------------------------------------------


def test_target_ramp_moves_in_a_straight_line_at_its_speed_and_lands_exactly():
    block = TargetRamp([0.0, 0.0, 0.0])
    p = np.array([1e-3, 0.0])
    x = np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    target = np.array([3 * MM, 4 * MM, 0.0])  # 5 mm away
    u = np.r_[target, 10 * MM]                  # 10 mm/s: 10 um per 1 ms tick
    y = np.zeros(7)
    for k in range(499):
        _ramp_update(k, x, u, p)
    np.testing.assert_allclose(x[:3], 4.99 * MM * target / np.linalg.norm(target), rtol=1e-12)
    np.testing.assert_allclose(x[3:6], 10 * MM * target / np.linalg.norm(target), rtol=1e-12)  # m/s
    assert x[6] == 0.0
    _ramp_update(499, x, u, p)
    np.testing.assert_array_equal(x[:3], target)
    _ramp_output(500, x, u, p, y)
    assert y[6] == 1.0
    assert block.outputs["p"].width == 3


# -- bad inputs ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make, field", [
    (lambda: LeastConstraint(plane_normal=(0, 0, 0)), "plane_normal"),
    (lambda: LeastConstraint(plane_normal=(1, 2)), "plane_normal"),
    (lambda: LeastConstraint(anisotropy_max=1.5), "anisotropy_max"),
    (lambda: LeastConstraint(wall_ratio_min=-0.1), "wall_ratio_min"),
    (lambda: ForceCorrector(shrink=0.0), "shrink"),
    (lambda: CleftMonitor(mu_p=-1e-3, distance=1.0), "mu_p"),
    (lambda: CleftMonitor(mu_p=1e-3, distance=0.0), "distance"),
    (lambda: CleftMonitor(mu_p=1e-3, distance=1.0, window=0), "window"),
    (lambda: CleftMonitor(mu_p=1e-3, distance=1.0, max_nodes=2.5), "max_nodes"),
    (lambda: CleftMonitor(mu_p=1e-3, distance=1.0, boost=1.0), "boost"),
    (lambda: TargetRamp([0.0, np.inf, 0.0]), "x0"),
])
def test_bad_block_arguments_raise_value_errors_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_records_layout_is_consistent():
    block = CleftMonitor(1 * MM, 1.0, max_nodes=3)
    assert block.states["table"].shape == (3, RECORD_SIZE)


def test_the_deprecated_stick_slip_friction_is_gone():
    import palpate.blocks.paper as paper
    import palpate.blocks.paper.cleft_following as module

    assert not hasattr(paper, "StickSlipFriction") and not hasattr(module, "stick_slip_anchor")
