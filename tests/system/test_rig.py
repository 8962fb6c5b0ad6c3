"""The rig (palpate.diagrams.exploration.rig): robot, tissue, sensor chain and position filter around a controller.

References: the Kelvin-Voigt equilibrium of a constant force F on a flat tissue of stiffness k,
indentation ``F / k`` (the damping and the robot's viscous friction vanish at rest), and with a
second spring k_e in parallel ``F / (k + k_e)``; at rest the sensor reads the force that holds the
probe, F; a moving average of a constant is that constant; the filtered noise the rig's
settings ask for (``RigSettings.filtered_noise``).
"""

import numpy as np
import pytest
from numba import njit

from palpate.blocks import Block, Constant, Gain, Sum
from palpate.diagrams.diagram import Diagram
from palpate.diagrams.exploration.palpation import PalpationSettings
from palpate.diagrams.exploration.rig import (
    BASE_PERIOD,
    CONTROL_PERIOD,
    FILTERED_FORCE_NOISE,
    RIG_OUTPUTS,
    RigSettings,
    rig_diagram,
)
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

K = 500.0  # N/m, the tissue
F = 0.5  # N, the controller's downward force: 80 steps of the 1/160 N quantizer
DAMPING = 20.0  # N s/m: with the robot's 2 N s/m and 0.5 kg, a damping ratio of 0.7 at sqrt(k / m) = 32 rad/s
ORIGIN = np.array([2e-3, -1e-3, 0.5e-3])  # m, world position of the robot's zero
DURATION = 2.0  # s; the transient decays as exp(-22 t)
EVERY = int(round(CONTROL_PERIOD / BASE_PERIOD))


def flat_tissue(stiffness=K):
    x = np.array([-0.05, 0.05])
    return Tissue(HeightMap(x, x, np.zeros((2, 2))), StiffnessMap.uniform(x, x, stiffness), damping=DAMPING,
                  friction=0.3)


def push(force=F):
    """A controller that presses down with ``force`` N and reads nothing."""
    d = Diagram(dt=None, name="push")
    d.add("push", Constant([0.0, 0.0, -force], sample_time=CONTROL_PERIOD))
    d.export_output("f", "push.y")
    return d


def push_with_bias(force=F):
    """``f = (0, 0, -force) + bias`` with ``bias`` an input the rig does not drive; ``f_seen`` echoes ``f_sensed``."""
    d = Diagram(dt=None, name="push_with_bias")
    d.add("push", Constant([0.0, 0.0, -force], sample_time=CONTROL_PERIOD))
    d.add("total", Sum("++", width=3, sample_time=CONTROL_PERIOD))
    d.add("seen", Gain(np.eye(3), sample_time=CONTROL_PERIOD))
    d.connect("push.y", "total.u1")
    d.export_input("bias", "total.u2", width=3)
    d.export_input("f_sensed", "seen.u", width=3)
    d.export_output("f", "total.y")
    d.export_output("f_seen", "seen.y")
    return d


@njit(cache=True)
def _spring_output(k, x, u, p, y):
    for i in range(3):
        y[i] = -p[0] * u[i]


class OriginSpring(Block):
    """An extra contact element: a spring of ``stiffness`` N/m from the world origin, ``f = -k_e p``."""

    output = staticmethod(_spring_output)

    def __init__(self, stiffness, **kw):
        super().__init__(**kw)
        self.declare_input("p", 3)
        self.declare_input("f_tissue", 3)
        self.declare_input("in_contact", 1)
        self.declare_output("f", 3)
        self.declare_param("stiffness", float(stiffness))
        self.declare_direct_feedthrough(("p", "f"))


def run(rig, log, bias=None, origin=ORIGIN, duration=DURATION):
    d = Diagram(dt=BASE_PERIOD, name="rig_test")
    d.add("rig", rig)
    if "bias" in rig.exported_inputs:
        d.add("bias", Constant(np.zeros(3) if bias is None else bias))
        d.connect("bias.y", "rig.bias")
    sim = d.compile(log=log, progress=False)
    sim.set_param("rig.origin.value", origin)
    return sim.run(duration=duration, log_every=EVERY)


def at_rest(res, name):
    """The samples of the second half of the run onwards, once the transient has decayed (from 1 s)."""
    return res[name][res.t >= DURATION / 2]


@pytest.fixture(scope="module")
def quiet():
    """The rig, noise-free, around the pushing controller, its robot starting on the surface."""
    rig = rig_diagram(flat_tissue(), push(), RigSettings(filtered_noise=0.0), x0=(0.0, 0.0, -ORIGIN[2]))
    return run(rig, [f"rig.{name}" for name in RIG_OUTPUTS] + ["rig.tissue.f"])


def test_a_constant_force_settles_at_the_kelvin_voigt_equilibrium(quiet):
    world = at_rest(quiet, "rig.p_world")
    np.testing.assert_allclose(world[:, 2], -F / K, rtol=1e-9)
    np.testing.assert_allclose(world[:, :2] - ORIGIN[:2], 0.0, atol=1e-12)  # a normal push: it did not move sideways
    np.testing.assert_allclose(at_rest(quiet, "rig.p"), world - ORIGIN, atol=1e-15)
    np.testing.assert_allclose(at_rest(quiet, "rig.v"), 0.0, atol=1e-9)  # the transient, exp(-22 t)
    np.testing.assert_allclose(at_rest(quiet, "rig.tissue.f"), np.tile([0.0, 0.0, F], (len(world), 1)), atol=1e-9)


def test_at_rest_the_sensor_reads_the_force_and_the_position_filter_passes_the_position(quiet):
    f = at_rest(quiet, "rig.f_sensed")
    np.testing.assert_allclose(f, np.tile([0.0, 0.0, F], (len(f), 1)), atol=1e-12)
    np.testing.assert_allclose(at_rest(quiet, "rig.f_raw"), f, atol=1e-12)
    np.testing.assert_allclose(at_rest(quiet, "rig.p_filtered"), at_rest(quiet, "rig.p"), atol=1e-15)


def test_the_sensed_force_equals_the_push_within_the_filtered_noise():
    rig = rig_diagram(flat_tissue(), push(), RigSettings(), seed=7, x0=(0.0, 0.0, -ORIGIN[2]))
    res = run(rig, ["rig.f_sensed", "rig.p_world"], duration=6.0)
    f = at_rest(res, "rig.f_sensed")  # 5 s, about 150 independent samples of the filtered noise (38 ms of memory)
    np.testing.assert_allclose(at_rest(res, "rig.p_world")[:, 2], -F / K, rtol=1e-9)  # the noise moves nothing
    np.testing.assert_allclose(f.std(axis=0), FILTERED_FORCE_NOISE, rtol=0.2)
    np.testing.assert_allclose(f.mean(axis=0), [0.0, 0.0, F], atol=FILTERED_FORCE_NOISE / 3)
    assert np.abs(f - [0.0, 0.0, F]).max() < 5 * FILTERED_FORCE_NOISE


def test_the_rig_exports_its_signals_the_controllers_outputs_and_its_undriven_inputs():
    rig = rig_diagram(flat_tissue(), push_with_bias(F - 0.2), RigSettings(filtered_noise=0.0),
                      x0=(0.0, 0.0, -ORIGIN[2]))
    assert set(rig.exported_outputs) == set(RIG_OUTPUTS) | {"f", "f_seen"}
    assert set(rig.exported_inputs) == {"bias"}  # f_sensed is wired inside
    assert {"robot", "origin", "world", "tissue", "chain", "pf_fast", "pf_dec", "pf_slow", "ctrl"} == set(rig.blocks)
    res = run(rig, ["rig.f_sensed", "rig.f_seen", "rig.f", "rig.p_world"], bias=[0.0, 0.0, -0.2])
    np.testing.assert_allclose(at_rest(res, "rig.p_world")[:, 2], -F / K, rtol=1e-9)
    np.testing.assert_allclose(res["rig.f_seen"], res["rig.f_sensed"], atol=0.0)
    np.testing.assert_allclose(res["rig.f"], np.tile([0.0, 0.0, -F], (len(res.t), 1)), atol=1e-15)


def test_an_extra_contact_element_adds_its_force_to_the_tissues():
    k_e = 300.0
    rig = rig_diagram(flat_tissue(), push(), RigSettings(filtered_noise=0.0), x0=(0.0, 0.0, -ORIGIN[2]),
                      extra_contact=OriginSpring(k_e))
    assert {"contact", "contact_sum"} <= set(rig.blocks)
    res = run(rig, ["rig.p_world", "rig.tissue.f", "rig.f_sensed", "rig.contact.f"], origin=np.zeros(3))
    depth = F / (K + k_e)
    np.testing.assert_allclose(at_rest(res, "rig.p_world")[:, 2], -depth, rtol=1e-9)
    np.testing.assert_allclose(at_rest(res, "rig.tissue.f")[:, 2], K * depth, rtol=1e-9)
    np.testing.assert_allclose(at_rest(res, "rig.contact.f")[:, 2], k_e * depth, rtol=1e-9)
    np.testing.assert_allclose(at_rest(res, "rig.f_sensed")[:, 2], F, atol=0.5 / 160)  # the sum, quantized


def test_bad_arguments_raise_value_errors_naming_them():
    tissue = flat_tissue()
    quiet_only = Diagram(dt=None, name="mute")
    quiet_only.add("push", Constant(np.zeros(3)))
    quiet_only.export_output("g", "push.y")
    with pytest.raises(ValueError, match="controller must have an output 'f'"):
        rig_diagram(tissue, quiet_only)
    clash = push()
    clash.export_output("p", "push.y")
    with pytest.raises(ValueError, match=r"controller outputs \['p'\] clash"):
        rig_diagram(tissue, clash)
    with pytest.raises(ValueError, match="settings must be a RigSettings"):
        rig_diagram(tissue, push(), PalpationSettings())
    with pytest.raises(ValueError, match="tissue must be"):
        rig_diagram("tissue", push())
    with pytest.raises(ValueError, match="controller must be a Block or a Diagram"):
        rig_diagram(tissue, "controller")
    with pytest.raises(ValueError, match="RigSettings.robot_mass"):
        RigSettings(robot_mass=0.0)
    with pytest.raises(ValueError, match="RigSettings.sensor_noise"):
        RigSettings(sensor_noise=-1.0)
