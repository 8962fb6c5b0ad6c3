"""HybridForceMotion: its control law, force regulation on flat and tilted surfaces, stability over
tissue stiffness 10-5000 N/m through the paper's sensor chain, the retract supervisor, bad parameters."""

import math

import numpy as np
import pytest

from palpate.blocks.paper.hybrid import APPROACH, FORCE_CONTROL, RETRACT, HybridForceMotion
from palpate.blocks.paper.paths import RasterPath
from palpate.blocks.sources import Constant
from palpate.diagrams import Diagram
from palpate.diagrams.exploration.sensing import raw_noise_for, sensor_chain
from palpate.plants import CartesianRobot, HeightMap, StiffnessMap, Tissue

F_D = 0.075
RESOLUTION = 0.01  # the paper's filtered force resolution, N (the noise std of the chain's output here)
MASS, VISCOUS = 0.5, 2.0
WN = 2 * math.pi * 10.0
KP, KD = WN**2, 2 * WN


def plane(slope_x=0.0):
    axis = np.linspace(-0.03, 0.03, 61)
    gx, _ = np.meshgrid(axis, axis)
    return HeightMap(axis, axis, slope_x * gx)


def scan_diagram(surface, stiffness, *, friction=0.0, normal=(0.0, 0.0, 1.0), line=(-5e-3, 5e-3), x0=None,
                 seed=3, **ctrl):
    """Robot + tissue + sensor chain + controller + a one-line gated raster along x at y = 0."""
    d = Diagram(2e-4)
    d.add("path", RasterPath((line[0], line[1], 0.0, 0.0), speed=2e-3, normal=normal, gated=True))
    d.add("ctrl", HybridForceMotion(MASS, KP, KD, normal=normal, force=F_D, viscous=VISCOUS, **ctrl))
    start = [line[0], 0.0, float(surface.height(line[0], 0.0)) + 1e-3] if x0 is None else x0
    d.add("robot", CartesianRobot(MASS, viscous=VISCOUS, x0=start))
    d.add("tissue", Tissue(surface, StiffnessMap.uniform(surface.x, surface.y, stiffness), friction=friction))
    d.add("chain", sensor_chain(noise_std=float(raw_noise_for(RESOLUTION)), seed=seed))
    d.connect("path.p", "ctrl.p_d")
    d.connect("path.v", "ctrl.v_d")
    d.connect("path.a", "ctrl.a_d")
    d.connect("robot.p", "ctrl.p", "tissue.p")
    d.connect("robot.v", "ctrl.v", "tissue.v")
    d.connect("chain.f_filtered", "ctrl.f_sensed")
    d.connect("ctrl.f", "robot.f")
    d.connect("tissue.f", "robot.f_ext", "chain.f")
    d.connect("ctrl.scanning", "path.go")
    return d


LOG = ["robot.p", "tissue.f", "tissue.in_contact", "ctrl.mode", "path.p", "path.line"]


def true_normal_force(res, normal):
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    return res["tissue.f"] @ n


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_holds_the_force_on_a_flat_surface_while_moving_tangentially(friction):
    sim = scan_diagram(plane(), 40.0, friction=friction).compile(log=LOG, log_every=5)
    res = sim.run(duration=30.0)
    assert res.stopped_by == "path"
    mode = res["ctrl.mode"][:, 0]
    started = res.t[np.argmax(mode == FORCE_CONTROL)]
    moving = (res.t > started + 2.0) & (res["path.line"][:, 0] == 0)
    assert moving.sum() > 2000 and np.all(mode[moving] == FORCE_CONTROL)
    f_n = res["tissue.f"][moving, 2]
    assert abs(f_n.mean() - F_D) < 0.2 * RESOLUTION
    assert np.abs(f_n - F_D).max() < RESOLUTION
    # friction acts along x only; the motion loop holds the path within a few tens of micrometres
    lateral = res["robot.p"][moving, :2] - res["path.p"][moving, :2]
    assert np.abs(lateral).max() < 50e-6
    # the probe sits at the static deflection F_d / k below the surface, within resolution / k
    depth = -res["robot.p"][moving, 2]
    assert abs(depth.mean() - F_D / 40.0) < 0.2 * RESOLUTION / 40.0


@pytest.mark.parametrize("stiffness", [10.0, 40.0, 500.0, 5000.0])
def test_force_loop_settles_from_10_to_5000_newton_per_metre(stiffness):
    sim = scan_diagram(plane(), stiffness, line=(-10e-3, 10e-3)).compile(log=LOG, log_every=5)
    res = sim.run(duration=40.0)
    state = sim.get_state("ctrl")
    assert state["retractions"] == 0
    last = res.t > res.t[-1] - 4.0
    f_n = res["tissue.f"][last, 2]
    assert np.all(res["ctrl.mode"][last, 0] == FORCE_CONTROL)
    assert abs(f_n.mean() - F_D) < 0.3 * RESOLUTION
    assert f_n.std() < 0.5 * RESOLUTION
    assert np.all(res["tissue.in_contact"][last, 0] == 1.0)


def test_the_a_priori_normal_is_a_parameter_changeable_between_runs():
    tilt = math.radians(30.0)
    surface = plane(math.tan(tilt))
    true_n = np.array([-math.sin(tilt), 0.0, math.cos(tilt)])
    sim = scan_diagram(surface, 200.0, normal=(0.0, 0.0, 1.0)).compile(log=LOG, log_every=5)
    runs = {}
    for name, normal in (("vertical", (0.0, 0.0, 1.0)), ("true", true_n)):
        sim.reset()
        sim.set_param("ctrl.normal", normal)
        sim.set_param("path.normal", normal)
        res = sim.run(duration=30.0)
        steady = (res["ctrl.mode"][:, 0] == FORCE_CONTROL) & (res.t > res.t[np.argmax(res["ctrl.mode"][:, 0] == 1)] + 2)
        runs[name] = res["tissue.f"][steady].mean(axis=0)
    # frictionless: the contact force is along the true normal, and the controller regulates its w part
    assert runs["vertical"][2] == pytest.approx(F_D, abs=0.002)
    assert np.linalg.norm(runs["vertical"]) == pytest.approx(F_D / math.cos(tilt), abs=0.002)
    assert np.linalg.norm(runs["true"]) == pytest.approx(F_D, abs=0.002)
    np.testing.assert_allclose(runs["true"] / np.linalg.norm(runs["true"]), true_n, atol=0.01)


def test_retracts_when_the_force_exceeds_the_limit():
    # the probe starts 5 mm deep in 40 N/m tissue: 0.2 N, above the 0.15 N limit
    d = scan_diagram(plane(), 40.0, x0=[-5e-3, 0.0, -5e-3])
    sim = d.compile(log=LOG, log_every=5)
    res = sim.run(duration=30.0)
    mode = res["ctrl.mode"][:, 0]
    assert sim.get_state("ctrl")["retractions"] == 1
    first_retract = np.argmax(mode == RETRACT)
    assert mode[0] == APPROACH and first_retract > 0 and np.all(mode[:first_retract] != RETRACT)
    after = np.argmax((np.arange(mode.size) > first_retract) & (mode == APPROACH))
    assert after > first_retract
    f_n = res["tissue.f"][:, 2]
    assert f_n[after:].max() < 0.15
    assert f_n[-2000:].mean() == pytest.approx(F_D, abs=0.2 * RESOLUTION)
    assert res.stopped_by == "path"


def law(mode, ins, integral, ref, normal, force=F_D, fkp=0.05, kv=10.0, v_app=1e-3, v_ret=2e-3):
    """The docstring's control law, written out."""
    w = np.asarray(normal) / np.linalg.norm(normal)
    W_bar = np.eye(3) - np.outer(w, w)
    m = np.full(3, MASS)
    a_m = ins["a_d"] + KD * (ins["v_d"] - ins["v"]) + KP * (ins["p_d"] - ins["p"])
    f_w, v_w, p_w, m_w = w @ ins["f_sensed"], w @ ins["v"], w @ ins["p"], m @ (w * w)
    if mode == FORCE_CONTROL:
        F_w = -(force + fkp * (force - f_w) + integral) - m_w * kv * v_w
    elif mode == APPROACH:
        F_w = m_w * (KP * (ref - p_w) + KD * (-v_app - v_w))
    else:
        F_w = m_w * (KP * (ref - p_w) + KD * (v_ret - v_w))
    return m * (W_bar @ a_m) + F_w * w + VISCOUS * ins["v"], W_bar @ ins["f_sensed"], f_w


@pytest.mark.parametrize("mode", [APPROACH, FORCE_CONTROL, RETRACT])
def test_output_is_the_documented_law(mode):
    normal = np.array([0.2, -0.3, 1.0])
    ins = {"p_d": np.array([1e-3, 2e-3, -1e-3]), "v_d": np.array([2e-3, 0.0, 1e-3]),
           "a_d": np.array([0.01, 0.0, -0.02]),
           "p": np.array([1.1e-3, 1.9e-3, -1.5e-3]), "v": np.array([1e-3, -1e-3, 2e-3]),
           "f_sensed": np.array([0.01, -0.02, 0.06])}
    d = Diagram(1e-3)
    ctrl = d.add("ctrl", HybridForceMotion(MASS, KP, KD, normal=normal, viscous=VISCOUS, initial_mode=mode))
    for name, value in ins.items():
        d.add(f"in_{name}", Constant(value))
        d.connect(f"in_{name}.y", ctrl[name])
    sim = d.compile(log=["ctrl.f", "ctrl.motion_force", "ctrl.normal_force", "ctrl.mode", "ctrl.scanning"])
    res = sim.run(steps=2)
    w = normal / np.linalg.norm(normal)
    f0, motion_force, f_w = law(mode, ins, 0.0, w @ ins["p"], normal)
    np.testing.assert_allclose(res["ctrl.f"][0], f0, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["ctrl.motion_force"][0], motion_force, atol=1e-15)
    assert res["ctrl.normal_force"][0, 0] == pytest.approx(f_w, abs=1e-15)
    assert res["ctrl.mode"][0, 0] == mode and res["ctrl.scanning"][0, 0] == float(mode == FORCE_CONTROL)
    # after two ticks (f_w = 0.064 N): the approach has switched to force control (threshold 0.0375 N),
    # force control has integrated twice, the retract goes on (release at 0.01875 N) with r raised once
    state = sim.get_state("ctrl")
    if mode == APPROACH:
        assert state["mode"] == FORCE_CONTROL
    elif mode == FORCE_CONTROL:
        assert state["integral"] == pytest.approx(2.0 * 1e-3 * 2 * (F_D - f_w))
    else:
        f1, _, _ = law(mode, ins, 0.0, w @ ins["p"] + 2e-3 * 1e-3, normal)
        np.testing.assert_allclose(res["ctrl.f"][1], f1, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kwargs, field", [
    (dict(mass=0.0), "mass"), (dict(kp=-1.0), "kp"), (dict(normal=(0, 0, 0)), "normal"),
    (dict(force=0.0), "force"), (dict(force=0.2, force_limit=0.15), "force_limit"),
    (dict(force_ki=-1.0), "force_ki"), (dict(approach_speed=0.0), "approach_speed"),
    (dict(retract_speed=np.inf), "retract_speed"), (dict(contact_fraction=1.5), "contact_fraction"),
    (dict(release_fraction=0.6), "release_fraction"), (dict(viscous=[1.0, 2.0]), "viscous"),
    (dict(initial_mode=7), "initial_mode"),
])
def test_bad_parameters_raise_naming_the_field(kwargs, field):
    args = dict(mass=MASS, kp=KP, kd=KD)
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^HybridForceMotion {field}"):
        HybridForceMotion(**args)
