"""Raster and cycloid paths: geometry against Eq. (3) and the raster's closed form, timing, coverage, gating."""

import math

import numpy as np
import pytest
from scipy.special import ellipeinc

from palpate.blocks.paper.projections import tangent_frame
from palpate.blocks.paper.paths import CycloidPath, RasterPath, plane_area
from palpate.blocks.sources import Constant
from palpate.diagrams import Diagram

NORMAL = np.array([0.3, -0.2, 1.0])
ORIGIN = np.array([1e-3, -2e-3, 5e-3])
AREA = (-5e-3, 5e-3, -2e-3, 2e-3)
SPEED, ACCEL, T = 2e-3, 0.05, 1e-3
A_PAPER, B_PAPER = 1e-3 / math.pi, 2e-3


def run_path(block, duration=400.0, dt=T):
    d = Diagram(dt)
    d.add("path", block)
    sim = d.compile()
    return sim.run(duration=duration)


def in_plane(res):
    """(u, v, w) coordinates of the logged desired positions, and (du, dv) velocities."""
    e_u, e_v, e_w = tangent_frame(NORMAL)
    rel = res["path.p"] - ORIGIN
    vel = res["path.v"]
    return rel @ e_u, rel @ e_v, rel @ e_w, vel @ e_u, vel @ e_v


def rest_to_rest(length, speed=SPEED, accel=ACCEL):
    peak = min(speed, math.sqrt(length * accel))
    return length / peak + peak / accel


def trochoid_arc(phi, a, b):
    """Closed form: |r'| = (a + b) sqrt(1 - m cos^2(phi/2)), m = 4ab/(a+b)^2, so
    s(phi) = 2 (a + b) (E(pi/2 | m) - E(pi/2 - phi/2 | m))."""
    m = 4 * a * b / (a + b) ** 2
    return 2 * (a + b) * (ellipeinc(np.pi / 2, m) - ellipeinc(np.pi / 2 - np.asarray(phi) / 2, m))


@pytest.fixture(scope="module")
def raster():
    block = RasterPath(AREA, spacing=2e-3, speed=SPEED, normal=NORMAL, origin=ORIGIN, accel=ACCEL)
    return block, run_path(block)


@pytest.fixture(scope="module")
def cycloid():
    block = CycloidPath(AREA, spacing=2e-3, speed=SPEED, a=A_PAPER, b=B_PAPER, normal=NORMAL, origin=ORIGIN,
                        accel=ACCEL)
    return block, run_path(block)


def test_raster_is_the_boustrophedon_of_its_closed_form(raster):
    block, res = raster
    u, v, w, du, dv = in_plane(res)
    line = res["path.line"][:, 0]
    np.testing.assert_allclose(w, 0.0, atol=1e-15)
    levels = [-2e-3, 0.0, 2e-3]
    for j, vj in enumerate(levels):
        on = line == j
        np.testing.assert_allclose(v[on], vj, atol=1e-15)
        # segments do not start on a sample: the line's ends are reached within accel T^2 / 2
        end_gap = 0.5 * ACCEL * T**2 + 1e-15
        assert u[on].min() == pytest.approx(AREA[0], abs=end_gap) and u[on].max() == pytest.approx(AREA[1], abs=end_gap)
        assert np.all(np.diff(u[on]) * (1 if j % 2 == 0 else -1) >= -1e-15)
        conn = line == j + 0.5
        if j < 2:
            np.testing.assert_allclose(u[conn], AREA[1] if j % 2 == 0 else AREA[0], atol=1e-15)
    speed = np.hypot(du, dv)
    assert speed.max() == pytest.approx(SPEED, rel=1e-12)
    expected = 3 * rest_to_rest(10e-3) + 2 * rest_to_rest(2e-3)
    assert block.duration() == pytest.approx(expected, rel=1e-12)
    assert res.stopped_by == "path"
    assert res.t[-1] == pytest.approx(expected, abs=T)
    np.testing.assert_allclose(res["path.p"][-1], ORIGIN + tangent_frame(NORMAL)[0] * AREA[1]
                               + tangent_frame(NORMAL)[1] * 2e-3, atol=1e-12)


@pytest.mark.parametrize("which", ["raster", "cycloid"])
def test_velocity_and_acceleration_are_the_derivatives_of_the_position(which, request):
    _, res = request.getfixturevalue(which)
    p, v, a = res["path.p"], res["path.v"], res["path.a"]
    # central differences are off by (jump) T / 4 at a jump of the acceleration; at a corner the world
    # axes see two jumps of up to ACCEL each (the u and v parts) within one window
    np.testing.assert_allclose((p[2:] - p[:-2]) / (2 * T), v[1:-1], atol=ACCEL * T / 2)
    jumps = np.abs(np.diff(a, axis=0)).max(axis=1) > 0.2 * ACCEL
    dv = (v[2:] - v[:-2]) / (2 * T)
    smooth = ~(jumps[1:] | jumps[:-1])
    np.testing.assert_allclose(dv[smooth], a[1:-1][smooth], atol=2e-5)


def test_cycloid_follows_eq3_on_every_line_at_the_tangential_speed(cycloid):
    block, res = cycloid
    u, v, w, du, dv = in_plane(res)
    line, phi = res["path.line"][:, 0], res["path.phase"][:, 0]
    np.testing.assert_allclose(w, 0.0, atol=1e-15)
    phi_end = (AREA[1] - AREA[0]) / A_PAPER
    for j, vj in enumerate([-2e-3, 0.0, 2e-3]):
        on = line == j
        d, start = (1, AREA[0]) if j % 2 == 0 else (-1, AREA[1])
        eq3_u = A_PAPER * phi[on] - B_PAPER * np.sin(phi[on])
        eq3_v = A_PAPER - B_PAPER * np.cos(phi[on])
        np.testing.assert_allclose(u[on], start + d * eq3_u, atol=1e-12)
        np.testing.assert_allclose(v[on], vj - A_PAPER + eq3_v, atol=1e-12)
        # the first and last samples of a line are within accel T^2 / 2 of arc (|r'| >= b - a) of its ends
        gap = 0.5 * ACCEL * T**2 / (B_PAPER - A_PAPER)
        assert phi[on][0] == pytest.approx(0.0, abs=gap) and phi[on][-1] == pytest.approx(phi_end, abs=gap)
        arc = np.sum(np.hypot(np.diff(u[on]), np.diff(v[on])))
        assert arc == pytest.approx(trochoid_arc(phi_end, A_PAPER, B_PAPER), rel=1e-5)
    speed = np.hypot(du, dv)
    assert speed.max() == pytest.approx(SPEED, rel=1e-9)
    cruise = speed > 0.999 * SPEED
    assert cruise.mean() > 0.95
    line_time = rest_to_rest(trochoid_arc(phi_end, A_PAPER, B_PAPER))
    assert np.sum(line == 0) * T == pytest.approx(line_time, abs=2 * T)
    assert res.stopped_by == "path"


def crossings_per_point(a, b):
    """Closed form: mean number of solutions of a phi - b sin phi = c per c, = total variation of u per
    loop / advance per loop = 1 + 4 (b sin phi0 - a phi0) / (2 pi a), phi0 = arccos(a / b)."""
    phi0 = math.acos(a / b)
    return 1 + 4 * (b * math.sin(phi0) - a * phi0) / (2 * math.pi * a)


@pytest.mark.parametrize("a, b", [(A_PAPER, B_PAPER), (A_PAPER, 1e-3)], ids=["b/a=2pi (paper)", "b/a=pi"])
def test_cycloid_coverage_for_the_two_ratios_of_fig3(a, b):
    area = (0.0, 20e-3, 0.0, 0.0)
    res = run_path(CycloidPath(area, speed=5e-3, a=a, b=b, accel=1.0, sample_time=2e-4), duration=60.0,
                   dt=2e-4)
    on = res["path.line"][:, 0] == 0
    u, v = res["path.p"][on, 0], res["path.p"][on, 1]
    cs = np.linspace(6e-3, 14e-3, 801)
    counts = [np.count_nonzero(np.diff(np.sign(u - c))) for c in cs]
    assert np.mean(counts) == pytest.approx(crossings_per_point(a, b), rel=0.01)
    assert np.abs(v).max() == pytest.approx(b, rel=1e-6)
    middle = (u > 6e-3) & (u < 14e-3)
    for level in (-0.9 * b, -0.3 * b, 0.5 * b):
        crossings = np.count_nonzero(np.diff(np.sign(v[middle] - level)))
        assert crossings == pytest.approx(2 * 8e-3 / (2 * math.pi * a), abs=2)


def test_gated_path_waits_for_go():
    d = Diagram(T)
    d.add("go", Constant(0.0))
    d.add("path", RasterPath(AREA, gated=True))
    d.connect("go.y", "path.go")
    sim = d.compile()
    res = sim.run(steps=100)
    np.testing.assert_allclose(res["path.p"], np.tile([AREA[0], -2e-3, 0.0], (100, 1)), atol=1e-15)
    sim.set_param("go.value", 1.0)
    res = sim.run(steps=100)
    assert res["path.p"][-1, 0] > AREA[0]


def test_plane_area_covers_the_world_rectangle():
    area_xy = (-10e-3, 10e-3, -8e-3, 6e-3)
    u0, u1, v0, v1 = plane_area(area_xy, NORMAL, ORIGIN)
    e_u, e_v, _ = tangent_frame(NORMAL)
    J = np.array([[e_u[0], e_v[0]], [e_u[1], e_v[1]]])
    for x in area_xy[:2]:
        for y in area_xy[2:]:
            uv = np.linalg.solve(J, [x - ORIGIN[0], y - ORIGIN[1]])
            assert u0 - 1e-15 <= uv[0] <= u1 + 1e-15 and v0 - 1e-15 <= uv[1] <= v1 + 1e-15
    np.testing.assert_allclose(plane_area(area_xy, (0, 0, 1), (0, 0, 0)), area_xy, atol=1e-15)


@pytest.mark.parametrize("kwargs, field", [
    (dict(area=(1.0, 0.0, 0.0, 1.0)), "area"),
    (dict(area=(0.0, 1.0, 0.0)), "area"),
    (dict(area=(0.0, np.nan, 0.0, 1.0)), "area"),
    (dict(spacing=0.0), "spacing"),
    (dict(speed=-1.0), "speed"),
    (dict(accel=np.inf), "accel"),
    (dict(normal=(0.0, 0.0, 0.0)), "normal"),
    (dict(origin=(0.0, 1.0)), "origin"),
])
@pytest.mark.parametrize("cls", [RasterPath, CycloidPath])
def test_bad_inputs_raise_naming_the_field(cls, kwargs, field):
    args = dict(area=AREA)
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{cls.__name__} {field}|^{field}"):
        cls(**args)


@pytest.mark.parametrize("kwargs, field", [(dict(a=0.0), "a"), (dict(b=-1.0), "b"), (dict(a=2e-3, b=1e-3), "b")])
def test_bad_trochoid_raises_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^CycloidPath {field}"):
        CycloidPath(AREA, **kwargs)
