"""run_block (blocks/testing.py) against a compiled diagram: every block of the catalogue, bit for bit.

One diagram holds one instance of every public block, each fed by its own
Playback sources (one per input port, random rows), so one compile covers the
catalogue. The reference is the compiled loop; ``run_block`` runs the same
kernels from Python, so outputs (every tick) and states (after the last tick)
must be equal exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from palpate.blocks import (
    ODE, PID, RLS, Block, Chirp, ComputedTorque, Constant, Decimate, Demux, DiscreteIntegrator, DiscreteStateSpace,
    DiscreteTransferFunction, FirstOrderLowPass, Gain, MovingAverage, Mux, Playback, Product, Saturation, Selector,
    Sine, StateMachine, StateSpace, Step, Sum, TransferFunction, UnitDelay,
)
from palpate.blocks.delay import Delay
from palpate.blocks.function import Function
from palpate.blocks.kalman import KalmanFilter
from palpate.blocks.noise import BandLimitedNoise, WhiteNoise
from palpate.blocks.nonlinear import DeadZone, Quantizer, RateLimiter, Relay
from palpate.blocks.switch import Switch
from palpate.blocks.tables import LookupTable, LookupTable2D
from palpate.blocks.paper import (
    CleftMonitor, CycloidPath, ForceCorrector, HybridForceMotion, ImpedanceEstimator, ImpedanceModel, LeastConstraint,
    RasterPath, TargetRamp,
)
from palpate.blocks.paper.scan_estimation import IndentationCorrection, NormalRegressor
from palpate.plants import CartesianRobot, ForceSensor
from palpate.blocks.supervisory import Machine
from palpate.blocks.testing import run_block
from palpate.diagrams import Diagram
from palpate.diagrams.catalogue import public_blocks

DT = 1e-3
STEPS = 50
INHERITED = 3
MM = 1e-3


def _machine():
    m = Machine(modes=("wait", "ramp", "done"), inputs={"f": 1}, outputs={"y": 1}, registers={"f0": 1},
                params={"f_on": 0.2})
    f = m.input("f")
    m.transition("wait", "ramp", when=f > m.param("f_on"), latch={"f0": f})
    m.transition("ramp", "done", when=m.dwell >= 0.02)
    m.output("ramp", y=m.register("f0") + 2.0 * m.time)
    m.output("*", y=-1.0)
    return m


@njit(cache=True)
def _oscillator(t, x, u, p, dx):
    dx[0] = x[1]
    dx[1] = -p[0] * x[0] - 0.3 * x[1] + u[0]


@njit(cache=True)
def _norm_and_sum(u):
    return np.sqrt(u[0] * u[0] + u[1] * u[1]), u[0] + u[1]


def _tissue():
    from palpate.plants.fields import HeightMap, StiffnessMap
    from palpate.plants.tissue import Tissue

    axis = np.linspace(-0.02, 0.02, 5)
    return Tissue(HeightMap(axis, axis, np.zeros((5, 5))), StiffnessMap.uniform(axis, axis, 1000.0), damping=5.0)


AREA = (0.0, 0.01, 0.0, 0.004)

#: block name -> (factory, {input: (scale, shift)} for the random rows; default (1, 0))
FACTORIES = {
    "Chirp": (lambda: Chirp(2.0, 1.0, 20.0, 0.05), {}),
    "Constant": (lambda: Constant([1.0, -2.0]), {}),
    "Playback": (lambda: Playback(np.arange(30.0).reshape(10, 3)), {}),
    "Sine": (lambda: Sine([1.0, 2.0], [3.0, 5.0], phase=0.25, offset=0.5), {}),
    "Step": (lambda: Step(0.02, [1.0, 2.0]), {}),
    "Gain": (lambda: Gain([[1.0, 2.0, 0.5], [0.0, -1.0, 3.0]]), {}),
    "Product": (lambda: Product("*/"), {"u2": (1.0, 3.0)}),
    "Saturation": (lambda: Saturation(-0.5, 0.7), {}),
    "Sum": (lambda: Sum("+-+"), {}),
    "Demux": (lambda: Demux((1, 2)), {}),
    "Mux": (lambda: Mux((2, 1)), {}),
    "Selector": (lambda: Selector([2, 0, 2]), {}),
    "Decimate": (lambda: Decimate(4), {}),
    "FirstOrderLowPass": (lambda: FirstOrderLowPass(20.0, rate=2, offset=1), {}),
    "MovingAverage": (lambda: MovingAverage(5), {}),
    "UnitDelay": (lambda: UnitDelay([1.0, 2.0, 3.0]), {}),
    "DiscreteStateSpace": (lambda: DiscreteStateSpace(
        [[0.9, 0.1], [0.0, 0.8]], [[1.0], [0.5]], [[1.0, 0.0]], [[0.1]]), {}),
    "DiscreteTransferFunction": (lambda: DiscreteTransferFunction([0.2, 0.1], [1.0, -0.7]), {}),
    "StateSpace": (lambda: StateSpace(
        [[0.0, 1.0], [-100.0, -5.0]], [[0.0], [1.0]], [[1.0, 0.0]]), {}),
    "TransferFunction": (lambda: TransferFunction([10.0], [1.0, 10.0]), {}),
    "ODE": (lambda: ODE(
        _oscillator, [0.1, 0.0], inputs=1, params=[50.0], substeps=2), {}),
    "DiscreteIntegrator": (lambda: DiscreteIntegrator(2.0, lower=-0.01, upper=0.01), {}),
    "PID": (lambda: PID(2.0, 5.0, 0.01, 100.0, -1.0, 1.0), {}),
    "ComputedTorque": (lambda: ComputedTorque(
        1.0, 100.0, 20.0, viscous=1.0, coulomb=0.1), {}),
    "StateMachine": (lambda: StateMachine(_machine()),
                     {"f": (0.3, 0.0)}),
    "RLS": (lambda: RLS(2, forgetting=0.99), {}),
    "CycloidPath": (lambda: CycloidPath(
        AREA, speed=0.05, accel=5.0, stop=False), {}),
    "RasterPath": (lambda: RasterPath(
        AREA, speed=0.05, accel=5.0, stop=False), {}),
    "HybridForceMotion": (lambda: HybridForceMotion(1.0, 100.0, 20.0), {}),
    "ImpedanceModel": (lambda: ImpedanceModel(
        np.diag([100.0, 200.0, 300.0]), 1.0, 0.01), {}),
    "ImpedanceEstimator": (lambda: ImpedanceEstimator(DT), {}),
    "IndentationCorrection": (lambda: IndentationCorrection((0.0, 0.0, 1.0), 0.99, 0.01), {}),
    "NormalRegressor": (lambda: NormalRegressor((0.0, 0.0, 1.0), 30.0), {}),
    "CleftMonitor": (lambda: CleftMonitor(
        1 * MM, 2.5 * MM, max_nodes=5, window=2), {}),
    "ForceCorrector": (lambda: ForceCorrector(), {}),
    "LeastConstraint": (lambda: LeastConstraint(),
                        {}),
    "TargetRamp": (lambda: TargetRamp([0.0, 0.0, 0.0]),
                   {}),
    "CartesianRobot": (lambda: CartesianRobot(
        1.0, viscous=2.0, coulomb=0.1), {}),
    "ForceSensor": (lambda: ForceSensor(rate=2), {}),
    "Tissue": (_tissue, {"p": (1 * MM, -0.5 * MM), "v": (0.01, 0.0)}),
    "Delay": (lambda: Delay(3), {}),
    "Function": (lambda: Function(_norm_and_sum, inputs=2, outputs=2), {}),
    "KalmanFilter": (lambda: KalmanFilter([[1.0, 1e-3], [0.0, 1.0]], [[0.0], [1e-3]], [[1.0, 0.0]], 1e-4 * np.eye(2),
                                          [[1e-2]]), {}),
    "WhiteNoise": (lambda: WhiteNoise(0.1, seed=1, width=2), {}),
    "BandLimitedNoise": (lambda: BandLimitedNoise(0.01, seed=2, width=2), {}),
    "RateLimiter": (lambda: RateLimiter(100.0, -50.0), {}),
    "DeadZone": (lambda: DeadZone(-0.2, 0.3), {}),
    "Quantizer": (lambda: Quantizer(0.1), {}),
    "Relay": (lambda: Relay(0.5, -0.5), {}),
    "Switch": (lambda: Switch(2), {"select": (1.0, 1.0)}),
    "LookupTable": (lambda: LookupTable([-1.0, 0.0, 2.0], [1.0, 0.0, 4.0]), {}),
    "LookupTable2D": (lambda: LookupTable2D([-1.0, 0.0, 1.0], [-2.0, 2.0], [[0.0, 1.0], [2.0, 3.0], [4.0, 6.0]]), {}),
}


def test_every_public_block_has_a_case():
    names = {cls.__name__ for _, cls in public_blocks() if issubclass(cls, Block)}
    assert sorted(names - set(FACTORIES)) == []


def _inputs(block: Block, rng, shifts) -> dict[str, np.ndarray]:
    out = {}
    for name, port in block.inputs.items():
        scale, shift = shifts.get(name, (1.0, 0.0))
        width = INHERITED if port.width is None else port.width
        out[name] = shift + scale * rng.standard_normal((STEPS, width))
    return out


@pytest.fixture(scope="module")
def compiled():
    """(cases, simulator, results): every block fed by its own Playbacks in one diagram."""
    rng = np.random.default_rng(3)
    d = Diagram(DT)
    cases = {}
    for name, (factory, shifts) in FACTORIES.items():
        block = factory()
        inputs = _inputs(block, rng, shifts)
        d.add(name, block)
        for port, rows in inputs.items():
            d.add(f"{name}_{port}", Playback(rows))
            d.connect(f"{name}_{port}.y", f"{name}.{port}")
        cases[name] = (block, inputs)
    sim = d.compile(log="all")
    res = sim.run(steps=STEPS)
    return cases, sim, res


@pytest.mark.parametrize("name", list(FACTORIES))
def test_run_block_matches_the_compiled_diagram_bit_for_bit(compiled, name):
    cases, sim, res = compiled
    block, inputs = cases[name]
    run = run_block(block, inputs, steps=STEPS, dt=DT)
    assert set(run.outputs) == set(block.outputs)
    for port, values in run.outputs.items():
        np.testing.assert_array_equal(values, res[f"{name}.{port}"].reshape(STEPS, -1), err_msg=f"{name}.{port}")
    for state, rows in run.states.items():
        np.testing.assert_array_equal(rows[-1], np.ravel(sim.get_state(f"{name}.{state}")),
                                      err_msg=f"{name} state {state}")


def test_the_users_block_is_not_changed():
    block = UnitDelay()
    assert block.outputs["y"].width is None
    states = {n: v.copy() for n, v in block.states.items()}
    run = run_block(block, {"u": np.ones((5, 4))})
    assert run.outputs["y"].shape == (5, 4) and block.outputs["y"].width is None
    assert {n: v.tolist() for n, v in block.states.items()} == {n: v.tolist() for n, v in states.items()}


def test_states_are_after_each_ticks_update_and_outputs_hold_between_due_ticks():
    u = np.arange(1.0, 13.0).reshape(12, 1)
    run = run_block(UnitDelay(rate=3, offset=1), {"u": u})
    # due at ticks 1, 4, 7, 10: y is the input of the previous due tick (0 before), held in between
    expected_y = [0, 0, 0, 0, 2, 2, 2, 5, 5, 5, 8, 8]
    np.testing.assert_array_equal(run.outputs["y"][:, 0], expected_y)
    state = next(iter(run.states.values()))[:, 0]
    np.testing.assert_array_equal(state, [0, 2, 2, 2, 5, 5, 5, 8, 8, 8, 11, 11])


def test_constant_inputs_and_steps():
    run = run_block(MovingAverage(4), {"u": [1.0, 2.0]}, steps=6)
    np.testing.assert_array_equal(run.outputs["y"][:, 1], [0.5, 1.0, 1.5, 2.0, 2.0, 2.0])
    np.testing.assert_array_equal(run.t, np.arange(6) * 1e-3)
    with pytest.raises(ValueError, match="give steps"):
        run_block(MovingAverage(4), {"u": 1.0})
    with pytest.raises(ValueError, match="give a value for input 'u'"):
        run_block(MovingAverage(4), steps=3)
    with pytest.raises(ValueError, match="has no input 'v'; inputs: \\['u'\\]"):
        run_block(MovingAverage(4), {"u": 1.0, "v": 2.0}, steps=3)


def test_python_kernels_give_the_compiled_result():
    u = np.random.default_rng(0).standard_normal((40, 2))
    jitted = run_block(FirstOrderLowPass(30.0), {"u": u})
    plain = run_block(FirstOrderLowPass(30.0), {"u": u}, jit=False)
    np.testing.assert_allclose(plain.outputs["y"], jitted.outputs["y"], rtol=1e-14, atol=0)


def test_a_stopping_block_ends_the_run():
    run = run_block(Playback(np.ones((4, 1)), at_end="stop"), steps=10)
    assert run.stopped and 4 <= len(run.ticks) <= 5


def test_the_readme_example_runs(tmp_path, monkeypatch):
    from tests.test_readme import run_snippet

    ns = run_snippet("run-block", tmp_path, monkeypatch)
    assert ns["run"].outputs["y"].shape == (200, 2)
