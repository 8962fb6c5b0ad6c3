"""The rig: the simulated robot, tissue, force sensor and position filter around a controller, as
one nested diagram whose constants live here.

Every experiment (shape scanning, palpation, cleft following, the force-loop study) runs
the same physical set-up; only the controller and what drives it differ. On the sensor's
0.2 ms base tick (5 kHz)::

    ctrl.f --> robot (CartesianRobot) --p--> world = p + origin --> tissue (Tissue) --f--+--> chain (sensor_chain)
                 ^   \\--v--------------------------------------------> tissue.v      |     f_filtered (1 kHz)
                 |    \\--p--> position filter (40-tap average, 1/5 decimation,      +--> robot.f_ext
                 |            30-tap average: the force chain's filters) --> p_filtered (1 kHz)
                 +---- ctrl (the given controller, a Block or a nested Diagram)

The controller's inputs named ``p`` and ``v`` (the robot's position and velocity, robot
frame: ``world = p + origin``), ``f_sensed`` (the filtered sensor reading, N, 1 kHz) and
``p_filtered`` (the position through the same filter, so that position and force have the
same group delay for estimation) are wired inside the rig; its output ``f`` drives the
robot (N). Every other input of the controller is an input of the rig, and every output
of the controller an output of the rig, under the same name (``rig.p_d``, ``rig.mode``);
the rig also exports ``p``, ``v``, ``p_world``, ``f_sensed``, ``p_filtered`` and ``f_raw``
(the sensor's 5 kHz reading). Inner blocks (for ``log``, ``set_param``, ``get_state``):
``robot``, ``origin``, ``world``, ``tissue``, ``chain`` (``chain.sensor``, ...),
``pf_fast``, ``pf_dec``, ``pf_slow``, ``ctrl``, and with ``extra_contact`` ``contact``
and ``contact_sum``.

The physical constants are the fields of :class:`RigSettings`; the module constants below
are its defaults.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from palpate.blocks import Block, ComputedTorque, Constant, Decimate, MovingAverage, Sum
from palpate.diagrams.diagram import Diagram
from palpate.plants.robot import CartesianRobot
from palpate.plants.tissue import Tissue

from .sensing import DECIMATION, FAST_TAPS, SAMPLE_PERIOD, SLOW_TAPS, predicted_noise_std, raw_noise_for, sensor_chain

__all__ = [
    "RigSettings", "rig_diagram", "controller_ports", "BASE_PERIOD", "CONTROL_PERIOD", "ROBOT_MASS", "ROBOT_VISCOUS",
    "ROBOT_COULOMB", "FILTERED_FORCE_NOISE", "SENSOR_RESOLUTION", "WIRED_INPUTS", "RIG_OUTPUTS",
]

BASE_PERIOD = SAMPLE_PERIOD
"""Base tick, s (5 kHz: the robot, the tissue and the force sensor)."""
CONTROL_PERIOD = 1e-3
"""Period of the controllers and of the filtered force and position, s (1 kHz)."""
ROBOT_MASS = 0.5
"""Moving mass per axis of the Cartesian robot, kg."""
ROBOT_VISCOUS = 2.0
"""Viscous friction per axis, N s/m."""
ROBOT_COULOMB = 0.0
"""Coulomb friction per axis, N (none by default: uncompensated near zero velocity it puts a dead band of
+-Fc into the normal force loop, larger than the 0.075 N setpoint's margin; set it to study that)."""
FILTERED_FORCE_NOISE = 0.01
"""Standard deviation of the filtered force per axis, N: the paper's 0.01 N resolution (the raw noise
is set to give it, :func:`palpate.diagrams.exploration.sensing.raw_noise_for`)."""
SENSOR_RESOLUTION = 1.0 / 160.0
"""Quantization step of the raw force reading, N (the paper's ATI Nano17, SI-25-0.25 calibration)."""

WIRED_INPUTS = ("p", "v", "f_sensed", "p_filtered")
"""Controller inputs the rig drives itself."""
RIG_OUTPUTS = ("p", "v", "p_world", "f_sensed", "p_filtered", "f_raw")
"""Signals the rig exports besides the controller's outputs."""


@dataclass(frozen=True)
class RigSettings:
    """The rig's physical constants; SI units.

    robot_mass (kg), robot_viscous (N s/m), robot_coulomb (N): the Cartesian robot per axis.
    filtered_noise: standard deviation of the *filtered* force per axis, N (0: a noise-free
        sensor); ``sensor_noise`` (raw, N) overrides it when given.
    sensor_resolution: quantization of the raw reading, N.
    """

    robot_mass: float = ROBOT_MASS
    robot_viscous: float = ROBOT_VISCOUS
    robot_coulomb: float = ROBOT_COULOMB
    filtered_noise: float = FILTERED_FORCE_NOISE
    sensor_noise: float | None = None
    sensor_resolution: float = SENSOR_RESOLUTION

    def __post_init__(self):
        for name, value in asdict(self).items():
            if value is None and name == "sensor_noise":
                continue
            positive = name in ("robot_mass", "sensor_resolution")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
                    value <= 0 if positive else value < 0):
                raise ValueError(f"RigSettings.{name} must be a {'positive' if positive else 'non-negative'} "
                                 f"finite number, got {value!r}")

    @property
    def raw_noise(self) -> float:
        """The raw sensor noise standard deviation, N."""
        if self.sensor_noise is not None:
            return float(self.sensor_noise)
        if self.filtered_noise == 0:
            return 0.0
        return float(raw_noise_for(self.filtered_noise, self.sensor_resolution))

    @property
    def force_noise_std(self) -> float:
        """The standard deviation of the filtered force an estimator should assume, N: the raw noise and
        the quantization through the chain (:func:`~palpate.diagrams.exploration.sensing.predicted_noise_std`),
        largest axis."""
        return float(np.max(predicted_noise_std(self.raw_noise, self.sensor_resolution)))

    def robot(self, x0=(0.0, 0.0, 0.0)) -> CartesianRobot:
        """The robot block, starting at rest at ``x0`` (m, robot frame)."""
        return CartesianRobot(self.robot_mass, viscous=self.robot_viscous, coulomb=self.robot_coulomb, x0=x0)

    def computed_torque(self, bandwidth: float, sample_time: float = CONTROL_PERIOD) -> ComputedTorque:
        """A computed-torque position controller with this robot's model (mass, viscous and Coulomb
        friction), critically damped at ``bandwidth`` Hz, running every ``sample_time`` s."""
        return ComputedTorque.critically_damped(self.robot_mass, bandwidth, viscous=self.robot_viscous,
                                                coulomb=self.robot_coulomb, sample_time=sample_time)


def controller_ports(controller) -> tuple[list[str], list[str]]:
    """(inputs, outputs) by name of a Block or of a Diagram's exported ports."""
    if isinstance(controller, Block):
        return list(controller.inputs), list(controller.outputs)
    if isinstance(controller, Diagram):
        return list(controller.exported_inputs), list(controller.exported_outputs)
    raise ValueError(f"controller must be a Block or a Diagram, got {type(controller).__name__}")


def rig_diagram(tissue: Tissue, controller, settings: RigSettings | None = None, *, seed: int = 0,
                x0=(0.0, 0.0, 0.0), extra_contact: Block | None = None, name: str = "rig") -> Diagram:
    """The rig of the module docstring around ``controller``, as a nested diagram (``dt=None``).

    tissue: a ``palpate.plants.Tissue``. controller: a Block or Diagram with an output ``f``
    (the actuator force, N) and any of the inputs of :data:`WIRED_INPUTS`. seed: the sensor
    noise seed (``chain.sensor.seed``). x0: the robot's start, m. extra_contact: an optional
    block with inputs ``p`` (world position), ``f_tissue``, ``in_contact`` and output ``f``
    whose force adds to the tissue's (a contact element outside the tissue model).
    Raises ValueError naming the argument.
    """
    s = RigSettings() if settings is None else settings
    if not isinstance(s, RigSettings):
        raise ValueError(f"settings must be a RigSettings, got {type(s).__name__}")
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    inputs, outputs = controller_ports(controller)
    if "f" not in outputs:
        raise ValueError(f"controller must have an output 'f' (the actuator force, N); it has {outputs}")
    clash = sorted(set(outputs) & set(RIG_OUTPUTS))
    if clash:
        raise ValueError(f"controller outputs {clash} clash with the rig's own outputs {list(RIG_OUTPUTS)}")
    d = Diagram(dt=None, name=name)
    d.add("robot", s.robot(x0))
    d.add("origin", Constant(np.zeros(3)))
    d.add("world", Sum("++", width=3))
    d.add("tissue", tissue)
    d.add("chain", sensor_chain(noise_std=s.raw_noise, resolution=s.sensor_resolution, seed=seed))
    d.add("pf_fast", MovingAverage(FAST_TAPS, sample_time=SAMPLE_PERIOD))
    d.add("pf_dec", Decimate(DECIMATION, mode="sample", sample_time=SAMPLE_PERIOD))
    d.add("pf_slow", MovingAverage(SLOW_TAPS, sample_time=SAMPLE_PERIOD * DECIMATION))
    d.add("ctrl", controller)
    d.connect("robot.p", "world.u1", "pf_fast.u")
    d.connect("origin.y", "world.u2")
    d.connect("world.y", "tissue.p")
    d.connect("robot.v", "tissue.v")
    d.connect("pf_fast.y", "pf_dec.u")
    d.connect("pf_dec.y", "pf_slow.u")
    if extra_contact is None:
        d.connect("tissue.f", "chain.f", "robot.f_ext")
    else:
        d.add("contact", extra_contact)
        d.add("contact_sum", Sum("++", width=3))
        d.connect("world.y", "contact.p")
        d.connect("tissue.f", "contact.f_tissue", "contact_sum.u1")
        d.connect("tissue.in_contact", "contact.in_contact")
        d.connect("contact.f", "contact_sum.u2")
        d.connect("contact_sum.y", "chain.f", "robot.f_ext")
    wired = {"p": "robot.p", "v": "robot.v", "f_sensed": "chain.f_filtered", "p_filtered": "pf_slow.y"}
    for port in inputs:
        if port in wired:
            d.connect(wired[port], f"ctrl.{port}")
        else:
            d.export_input(port, f"ctrl.{port}")
    d.connect("ctrl.f", "robot.f")
    for port in outputs:
        d.export_output(port, f"ctrl.{port}")
    for port, source in (("p", "robot.p"), ("v", "robot.v"), ("p_world", "world.y"), ("f_sensed", "chain.f_filtered"),
                         ("p_filtered", "pf_slow.y"), ("f_raw", "chain.f_raw")):
        d.export_output(port, source)
    return d
