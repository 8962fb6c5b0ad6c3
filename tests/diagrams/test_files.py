"""Diagrams saved and loaded (TOML and JSON), parameters saved and loaded: exact, or refused by name.

One diagram holds every block that serialises, each built with arguments away from its
defaults (infinite limits, inherited widths, arrays, maps, a cleft, a state machine, an
ODE's right-hand side). It is saved in both formats and loaded, and each block as loaded
runs beside the original under ``run_block`` (plain Python kernels, no compile): packed
parameters, outputs and states bit for bit. Compiled diagrams (the README's loop, a
nested diagram, the parameter files) are compared on their compiled trajectories.
"""

import json
import math
import tomllib

import numpy as np
import pytest
from numba import njit

from palpate.diagrams import Diagram, DiagramError
from palpate.diagrams.files import FORMAT, VERSION, diagram_to_dict

from ..loops import feedback_loop

INF = math.inf
STEPS = 60
DT = 2e-4


@njit(cache=True)
def oscillator(t, x, u, p, dx):
    """A damped oscillator driven by u: the ODE's right-hand side, saved by name."""
    dx[0] = x[1]
    dx[1] = -p[0] * x[0] - p[1] * x[1] + u[0]


@njit(cache=True)
def weighted_sum(u1, u2):
    """A Function block's fn, saved by name."""
    return 2.0 * u1[0] - u2[1], u1[1] * u2[0]


from palpate.blocks import Gain  # noqa: E402


class Scaled(Gain):
    """A user's block class at module level: saved by name, with its own constructor's arguments."""

    def __init__(self, factor=2.0, **kw):
        super().__init__(2.0 * factor, **kw)


def wall_friction(x, y):
    """A cleft's friction along its curve, saved by name."""
    return 0.1 + 0.05 * np.tanh(100.0 * x)


def machine():
    """A state machine using every kind of expression: inputs, registers, params, time, dwell, clock, waves, norms."""
    from palpate.blocks.supervisory import Machine

    m = Machine(modes=("wait", "push", "hold", "done"), inputs={"f": 3, "go": 1}, outputs={"cmd": 3, "level": 1},
                registers={"f0": 3, "n": 1}, register_initial={"n": 2.0},
                params={"limit": 0.02, "gain": [1.0, 2.0, 3.0]}, frequencies=(2.0, 5.0), terminal=("done",))
    f, go = m.input("f"), m.input("go")
    m.transition("wait", "push", when=(go > 0.5) & (m.dwell >= 3 * m.period),
                 latch={"f0": f, "n": m.register("n") + 1})
    m.transition("push", "hold", when=(f.norm() >= m.param("limit")) | (m.time > 0.004))
    m.transition(("push", "hold"), "wait", when=~(m.clock < 0.02), name="again")
    m.transition("*", "done", when=m.register("n") > 50.0)
    m.output("*", level=m.const(-1.0))
    m.output("push", cmd=m.param("gain") * m.sin(0) + m.register("f0") / m.period,
             level=2.5 * m.time + m.cos(1))
    m.output(("hold", "wait"), cmd=np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0.5]]) @ f,
             level=m.param("limit") * 3)
    return m


def _tissue():
    from palpate.plants import Tissue
    from palpate.plants.cleft import Cleft
    from palpate.plants.fields import HeightMap, StiffnessMap
    from palpate.plants.tissue import Relaxation

    x = np.linspace(-0.01, 0.01, 6)
    y = np.linspace(-0.01, 0.01, 5)
    surface = HeightMap(x, y, 1e-3 * np.sin(100 * x)[None, :] * np.cos(80 * y)[:, None])
    stiffness = StiffnessMap(x, y, 200.0 + 50.0 * np.outer(np.ones(5), np.linspace(0, 1, 6)))
    cleft = Cleft([[-0.008, -0.002], [0.0, 0.001], [0.008, 0.0]], 1e-3, 400.0, friction=wall_friction, spline=True,
                  samples=32)
    return Tissue(surface, stiffness, damping=2.0, friction=0.2, relaxation=Relaxation(220.0, 150.0, 0.5),
                  clefts=(cleft,), mass=1e-3, probe_radius=3e-3)


def _stateful():
    from palpate.blocks import StateMachine

    return StateMachine(machine(), sample_time=2e-3)


def _factories() -> dict:
    """Name -> a function making that block with arguments away from its defaults."""
    import palpate.blocks as B
    import palpate.blocks.paper as P
    from palpate.blocks.paper.scan_estimation import IndentationCorrection, NormalRegressor
    from palpate.plants import CartesianRobot, ForceSensor

    A = [[0.9, 0.1], [0.0, 0.8]]
    return {
        "Constant": lambda: B.Constant([1.5, -2.0]),
        "Step": lambda: B.Step(time=0.004, final=[2.0, 3.0], initial=-1.0),
        "Sine": lambda: B.Sine(amplitude=0.3, frequency=7.0, phase=0.2, offset=0.1, sample_time=2e-3),
        "Chirp": lambda: B.Chirp(amplitude=0.5, f0=1.0, f1=20.0, duration=0.05, phase=0.1, offset=-0.2),
        "Playback": lambda: B.Playback(np.arange(12.0).reshape(6, 2) / 7.0, at_end="hold"),
        "Gain": lambda: B.Gain([[1.0, 2.0], [0.5, -1.0]]),
        "Sum": lambda: B.Sum("+-+", width=None),
        "Product": lambda: B.Product(ops="*/"),
        "Saturation": lambda: B.Saturation(lower=-0.05, upper=INF),
        "Mux": lambda: B.Mux([1, 2]),
        "Demux": lambda: B.Demux([2, 1]),
        "Selector": lambda: B.Selector([2, 0], input_width=None),
        "UnitDelay": lambda: B.UnitDelay(initial=0.25, width=None),
        "FirstOrderLowPass": lambda: B.FirstOrderLowPass(30.0, initial=0.2),
        "MovingAverage": lambda: B.MovingAverage(7, rate=2, offset=1),
        "Decimate": lambda: B.Decimate(3, mode="sample", offset=1, initial=0.5, width=None),
        "DiscreteStateSpace": lambda: B.DiscreteStateSpace(A, [[0.0], [1.0]], [[1.0, 0.0]], [[0.1]], x0=[0.1, 0.0]),
        "StateSpace": lambda: B.StateSpace([[0.0, 1.0], [-200.0, -4.0]], [[0.0], [2.0]], [[1.0, 0.0]], 0.0, method="bilinear",
                                   prewarp=5.0),
        "DiscreteTransferFunction": lambda: B.DiscreteTransferFunction([0.1, 0.2], [1.0, -0.5], width=None),
        "TransferFunction": lambda: B.TransferFunction([1.0], [0.01, 1.0], method="zoh"),
        "PID": lambda: B.PID(kp=2.0, ki=3.0, kd=0.1, derivative_filter=50.0, lower=-INF, upper=0.2, width=None),
        "DiscreteIntegrator": lambda: B.DiscreteIntegrator(gain=2.0, method="trapezoidal", initial=0.1, lower=-1.0,
                                                   upper=INF),
        "ComputedTorque": lambda: B.ComputedTorque(0.5, [100.0, 120.0, 140.0], 20.0, viscous=0.3, coulomb=0.01,
                                           coulomb_velocity="measured"),
        "RLS": lambda: B.RLS(2, initial_covariance=100.0, initial_estimate=[0.5, -0.5], forgetting=0.99,
                     covariance_cap=None),
        "ODE": lambda: B.ODE(oscillator, [0.01, 0.0], inputs=1, params={"k": 400.0, "c": 3.0}, substeps=2, method="heun"),
        "StateMachine": lambda: _stateful(),
        "Delay": lambda: B.Delay(3, initial=[0.5, -0.5], width=None),
        "Function": lambda: B.Function(weighted_sum, inputs=[2, 2], outputs=2, feedthrough=False, label="mix"),
        "KalmanFilter": lambda: B.KalmanFilter([[1.0, DT], [0.0, 1.0]], [[0.0], [DT]], [[1.0, 0.0]], np.diag([1e-6, 1e-4]),
                                               [[1e-4]], x0=[0.02, 0.0], P0=np.eye(2)),
        "WhiteNoise": lambda: B.WhiteNoise([0.1, 0.2], seed=11, mean=[0.0, 1.0], unit="N"),
        "BandLimitedNoise": lambda: B.BandLimitedNoise(1e-3, seed=5, width=3),
        "DeadZone": lambda: B.DeadZone(-0.025, 0.025, width=None),
        "Quantizer": lambda: B.Quantizer(0.005),
        "RateLimiter": lambda: B.RateLimiter(5.0, -INF, initial=0.01),
        "Relay": lambda: B.Relay(0.03, 0.015, on_value=2.0, off_value=-1.0),
        "Switch": lambda: B.Switch(2, width=None),
        "LookupTable": lambda: B.LookupTable([0.0, 0.01, 0.03, 0.1], [0.0, 1.0, -1.0, 2.0], extrapolate="linear"),
        "LookupTable2D": lambda: B.LookupTable2D([0.0, 0.02, 0.05], [0.0, 0.05], [[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]]),
        "LeastConstraint": lambda: P.LeastConstraint(plane_normal=(0.0, 0.6, 0.8), anisotropy_max=0.7),
        "ForceCorrector": lambda: P.ForceCorrector(plane_normal=None, shrink=0.4),
        "CleftMonitor": lambda: P.CleftMonitor(1e-3, 0.05, max_nodes=50, window=4, remedy=False),
        "TargetRamp": lambda: P.TargetRamp([0.001, 0.002, 0.0]),
        "ImpedanceEstimator": lambda: P.ImpedanceEstimator(2e-3, force_noise_std=0.02, forgetting=0.999,
                                                   covariance_cap=None, with_reset=True, initial_bias=[0.0, 0.0, 0.01]),
        "HybridForceMotion": lambda: P.HybridForceMotion(0.5, 100.0, 20.0, normal=(0.0, 0.0, 1.0), force=0.05,
                                                 force_kp=0.5, initial_mode=1, sample_time=1e-3),
        "ImpedanceModel": lambda: P.ImpedanceModel([[300.0, 0, 0], [0, 300.0, 0], [0, 0, 500.0]], B=2.0, M=1e-3,
                                           initial_position=[0.0, 0.0, -1e-3]),
        "RasterPath": lambda: P.RasterPath((0.0, 0.004, 0.0, 0.004), spacing=0.001, speed=0.01, gated=False, stop=False),
        "CycloidPath": lambda: P.CycloidPath((0.0, 0.004, 0.0, 0.004), spacing=0.001, speed=0.01, a=2e-4, b=1e-3,
                                     origin=(0.0, 0.0, 0.001), stop=False),
        "NormalRegressor": lambda: NormalRegressor((0.0, 0.0, 1.0), 20.0, gate_force=0.01, settle=0.002, sample_time=1e-3),
        "IndentationCorrection": lambda: IndentationCorrection((0.0, 0.0, 1.0), 0.995, 0.01, min_stiffness=2.0,
                                                       sample_time=1e-3),
        "CartesianRobot": lambda: CartesianRobot(0.4, viscous=1.0, coulomb=0.02, force_limit=INF, x0=[0.0, 0.0, 0.002]),
        "ForceSensor": lambda: ForceSensor(noise_std=0.01, resolution=1 / 160, bias=[0.001, 0.0, -0.002], seed=7),
        "Tissue": lambda: _tissue(),
    }


def _blocks() -> dict:
    return {name: make() for name, make in _factories().items()}


SERIALISABLE = (
    "Constant", "Step", "Sine", "Chirp", "Playback", "Gain", "Sum", "Product", "Saturation", "Mux", "Demux", "Selector",
    "UnitDelay", "FirstOrderLowPass", "MovingAverage", "Decimate", "DiscreteStateSpace", "StateSpace",
    "DiscreteTransferFunction", "TransferFunction", "PID", "DiscreteIntegrator", "ComputedTorque", "RLS", "ODE",
    "StateMachine", "Delay", "Function", "KalmanFilter", "WhiteNoise", "BandLimitedNoise", "DeadZone", "Quantizer",
    "RateLimiter", "Relay", "Switch", "LookupTable", "LookupTable2D", "LeastConstraint", "ForceCorrector", "CleftMonitor", "TargetRamp", "ImpedanceEstimator",
    "HybridForceMotion", "ImpedanceModel", "RasterPath", "CycloidPath", "NormalRegressor", "IndentationCorrection",
    "CartesianRobot", "ForceSensor", "Tissue",
)
"""The blocks the README lists as saved exactly (its "Seeing and saving a diagram" section)."""


def _width(block, port) -> int:
    return port.declared_width or (3 if type(block).__name__ == "Selector" else 2)


def _inputs(block) -> dict:
    """A sine of its own for every input of ``block`` (width: the input's, else 2; 3 for the Selector)."""
    t = np.arange(STEPS)[:, None] * DT
    out = {}
    for i, (port, p) in enumerate(block.inputs.items()):
        width = _width(block, p)
        out[port] = 0.02 + 0.01 * np.arange(1, width + 1) * np.sin(2 * np.pi * 11.0 * t + 0.1 * (i + 1))
    return out


def _diagram_of(blocks: dict, name: str) -> Diagram:
    """``blocks`` in one diagram, each input exported."""
    d = Diagram(dt=DT, name=name)
    for block_name, block in blocks.items():
        d.add(block_name, block)
        for port, p in block.inputs.items():
            d.export_input(f"{block_name}_{port}", f"{block_name}.{port}", width=_width(block, p))
    return d


@pytest.mark.parametrize("name", SERIALISABLE)
def test_every_block_comes_back_bit_for_bit_from_toml_and_json(tmp_path, name):
    """Each block, as loaded from either file, packs the same parameters and runs the same trajectory."""
    from palpate.blocks.testing import run_block

    block = _factories()[name]()
    original = _diagram_of({name: block}, name)
    inputs = _inputs(block)
    want = run_block(block, inputs, steps=STEPS, dt=DT, jit=False)
    for fmt in ("toml", "json"):
        loaded = Diagram.load(original.save(tmp_path / f"{name}.{fmt}"))
        assert loaded.to_dict() == original.to_dict()
        again = loaded.blocks[name]
        assert type(again) is type(block)
        got = run_block(again, inputs, steps=STEPS, dt=DT, jit=False)
        serial = -1 if name == "ODE" else None  # an ODE's last kernel parameter numbers its instance (for messages)
        assert got.params[:serial].tobytes() == want.params[:serial].tobytes(), fmt
        for kind in ("outputs", "states"):
            for key, value in getattr(want, kind).items():
                assert getattr(got, kind)[key].tobytes() == value.tobytes(), (fmt, kind, key)


def test_a_loaded_diagram_compiles_to_the_same_trajectory(tmp_path):
    """The README's loop (a feedback loop, a filter, a PID with an infinite limit) through both formats."""
    d = _readme_loop()
    want = d.compile().run(steps=400, progress=False)
    for fmt in ("toml", "json"):
        got = Diagram.load(d.save(tmp_path / f"loop.{fmt}")).compile().run(steps=400, progress=False)
        for signal in ("ref.y", "err.y", "pid.y", "plant.y", "filt.y"):
            assert got[signal].tobytes() == want[signal].tobytes(), (fmt, signal)


def _readme_loop() -> Diagram:
    from palpate.blocks import PID, MovingAverage, Sine, StateSpace

    return feedback_loop(Diagram(dt=1e-3, name="loop"), ("ref", Sine(amplitude=0.01, frequency=1.0)), {
        "pid": PID(kp=200.0, ki=5000.0, kd=15.0, derivative_filter=200.0, upper=INF),
        "plant": StateSpace([[0, 1], [-200, -4]], [[0], [2]], [[1, 0]], [[0]], method="zoh"),
        "filt": MovingAverage(40),
    })


def test_the_table_makes_every_listed_block():
    assert tuple(_factories()) == SERIALISABLE


def test_a_diagram_of_every_block_reads_back_the_same(tmp_path):
    original = _diagram_of(_blocks(), "every_block")
    data = original.to_dict()
    assert data["format"] == FORMAT and data["version"] == VERSION == 1
    assert list(data) == ["format", "version", "name", "dt", "blocks", "connections", "inputs", "outputs"]
    for fmt in ("toml", "json"):
        assert Diagram.load(original.save(tmp_path / f"every.{fmt}")).to_dict() == data


def test_values_neither_format_holds_are_tagged(tmp_path):
    from palpate.blocks import PID

    d = Diagram(dt=1e-3, name="tags")
    d.add("pid", PID(kp=0.1 + 0.2, lower=-INF, upper=INF, width=None))
    d.export_input("u", "pid.u")
    d.export_output("y", "pid.y")
    args = d.to_dict()["blocks"]["pid"]["args"]
    assert args == {"kp": 0.1 + 0.2, "lower": {"float": "-inf"}, "upper": {"float": "inf"}, "width": {"none": True}}
    path = d.save(tmp_path / "tags.toml")
    raw = tomllib.loads(path.read_text())
    assert raw["blocks"]["pid"]["args"]["kp"] == 0.30000000000000004  # the shortest repr, exactly
    assert raw["inputs"] == {"u": {"targets": ["pid.u"], "width": {"none": True}}}
    assert raw["outputs"] == {"y": "pid.y"}
    again = Diagram.load(path).blocks["pid"]
    assert again.params["upper"] == INF and again.params["lower"] == -INF
    assert json.loads((d.save(tmp_path / "tags.json")).read_text())["blocks"]["pid"]["args"]["upper"] == {"float": "inf"}


def test_arrays_keep_their_dtype_and_shape():
    from palpate.diagrams.files import decode, encode

    for value in (np.arange(6, dtype=np.int32).reshape(2, 3), np.array([[1.5, -INF], [np.nan, 0.0]]),
                  np.zeros((0, 3)), np.array(True), np.float32([1.1, 2.2])):
        data = json.loads(json.dumps(encode(value, "v")))
        back = decode(data, "v")
        assert back.dtype == value.dtype and back.shape == value.shape
        assert back.tobytes() == value.tobytes()


def test_a_nested_diagram_with_exported_ports_round_trips(tmp_path):
    from palpate.blocks import Gain, MovingAverage, Sine, Sum

    inner = Diagram(name="filter")
    inner.add("ma", MovingAverage(3))
    inner.add("k", Gain(2.0))
    inner.connect("ma.y", "k.u")
    inner.export_input("x", "ma.u", width=1)
    inner.export_output("y", "k.y")
    d = Diagram(dt=1e-3, name="outer")
    d.add("src", Sine(amplitude=1.0, frequency=20.0))
    d.add("add", Sum("++"))
    d.add("filt", inner)
    d.connect("src.y", "add.u1")
    d.connect("filt.y", "add.u2")
    d.export_input("bias", "filt.x", width=1)
    d.export_output("out", "add.y")
    data = d.to_dict()
    assert data["blocks"]["filt"]["diagram"]["inputs"] == {"x": {"targets": ["ma.u"], "width": 1}}
    assert data["blocks"]["filt"]["diagram"]["outputs"] == {"y": "k.y"}
    assert data["blocks"]["filt"]["diagram"]["dt"] == {"none": True}
    for fmt in ("toml", "json"):
        again = Diagram.load(d.save(tmp_path / f"nested.{fmt}"))
        assert isinstance(again.blocks["filt"], Diagram) and again.to_dict() == data
        runs = []
        for diagram in (d, again):
            sim = diagram.compile()
            sim.set_input("bias", 0.5)
            runs.append(sim.run(steps=30, progress=False))
        for signal in ("out", "filt.ma.y", "add.y"):
            assert runs[0][signal].tobytes() == runs[1][signal].tobytes()


def test_a_users_block_class_is_saved_by_name_with_the_arguments_it_was_given(tmp_path):
    d = Diagram(dt=1e-3)
    d.add("k", Scaled(factor=3.0, rate=2))
    d.export_input("u", "k.u", width=1)
    entry = d.to_dict()["blocks"]["k"]
    assert entry == {"class": f"{__name__}:Scaled", "args": {"factor": 3.0, "rate": 2}}  # not Gain's 6.0
    again = Diagram.load(d.save(tmp_path / "k.json")).blocks["k"]
    assert type(again) is Scaled and again.params["gain"] == 6.0 and again.rate == 2


# -- refusals, each naming the block and why ---------------------------------------------


def test_a_lambda_a_closure_and_a_local_class_are_refused_naming_the_block():
    from palpate.blocks import ODE, Gain
    from palpate.diagrams.files import Unsaveable

    def local_rhs(t, x, u, p, dx):
        dx[0] = -x[0]

    d = Diagram(dt=1e-3)
    d.add("decay", ODE(local_rhs, [1.0]))
    with pytest.raises(Unsaveable, match=r"block 'decay', argument 'derivative'.*test_files:.*local_rhs is defined "
                                         r"inside a function \(a closure or local class\)"):
        d.to_dict()

    class MyGain(Gain):
        pass

    d = Diagram(dt=1e-3)
    d.add("g", MyGain(2.0))
    with pytest.raises(Unsaveable, match=r"block 'g': its class: .*MyGain is defined inside a function"):
        d.to_dict()

    from palpate.diagrams.files import encode

    with pytest.raises(Unsaveable, match=r"f: .*<lambda> is a lambda, which a file cannot name"):
        encode(lambda x: x, "f")


def test_a_block_changed_after_construction_is_refused():
    from palpate.blocks import Gain

    g = Gain(2.0)
    g.declare_param("extra", 1.0)
    d = Diagram(dt=1e-3)
    d.add("g", g)
    with pytest.raises(DiagramError, match=r"block 'g' \(Gain\): its params \['gain', 'extra'\].*changed after "
                                           r"construction"):
        d.to_dict()


def test_a_newer_version_and_a_foreign_file_are_refused(tmp_path):
    from palpate.blocks import Constant

    d = Diagram(dt=1e-3)
    d.add("c", Constant(1.0))
    data = d.to_dict()
    with pytest.raises(DiagramError, match=r"format version 2 by a newer palpate; this palpate reads version 1"):
        Diagram.from_dict({**data, "version": 2})
    with pytest.raises(DiagramError, match=r"not a palpate diagram \(format must be 'palpate-diagram'"):
        Diagram.from_dict({**data, "format": "other"})
    with pytest.raises(DiagramError, match=r"unknown keys \['extra'\]"):
        Diagram.from_dict({**data, "extra": 1})
    (tmp_path / "bad.toml").write_text("format = [\n")
    with pytest.raises(DiagramError, match=r"bad.toml: not valid TOML"):
        Diagram.load(tmp_path / "bad.toml")
    with pytest.raises(DiagramError, match=r"ends in \.toml or \.json"):
        d.save(tmp_path / "d.yaml")
    with pytest.raises(DiagramError, match=r"no such file"):
        Diagram.load(tmp_path / "missing.json")


def test_saving_is_atomic(tmp_path, monkeypatch):
    from palpate.blocks import Constant
    from palpate.diagrams import files

    d = Diagram(dt=1e-3)
    d.add("c", Constant(1.0))
    path = d.save(tmp_path / "d.toml")
    before = path.read_bytes()

    def broken(data, fmt):
        raise KeyboardInterrupt

    d.add("c2", Constant(2.0))
    monkeypatch.setattr(files, "dumps", broken)
    with pytest.raises(KeyboardInterrupt):
        d.save(path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["d.toml"]


# -- parameters on their own ----------------------------------------------------------------


def _loop():
    from palpate.blocks import PID, Sine, StateSpace, Sum

    d = Diagram(dt=1e-3, name="loop")
    d.add("ref", Sine(amplitude=[0.01, 0.02], frequency=1.0))
    d.add("err", Sum("+-"))
    d.add("pid", PID(kp=200.0, ki=5000.0, kd=15.0, derivative_filter=200.0, upper=INF))
    d.add("plant", StateSpace(np.kron(np.eye(2), [[0, 1], [-200, -4]]), np.kron(np.eye(2), [[0], [2]]),
                              np.kron(np.eye(2), [[1, 0]]), np.zeros((2, 2)), method="zoh"))
    d.connect("ref.y", "err.u1")
    d.connect("plant.y", "err.u2")
    d.connect("err.y", "pid.u")
    d.connect("pid.y", "plant.u")
    return d


def test_parameters_round_trip_through_json(tmp_path):
    sim = _loop().compile()
    sim.set_param("pid.kp", 123.25)
    sim.set_param("ref.amplitude", np.array([0.03, -0.01]))
    path = sim.save_params(tmp_path / "tuned.json")
    data = json.loads(path.read_text())
    assert list(data) == sim.params
    assert data["pid.kp"] == [123.25] and data["ref.amplitude"] == [0.03, -0.01]
    assert data["pid.upper"] == [{"float": "inf"}]
    fresh = _loop().compile()
    assert fresh.load_params(path) == sim.params
    for name in sim.params:
        assert fresh.get_param(name).tobytes() == sim.get_param(name).tobytes()
    a, b = sim.run(steps=200, progress=False), fresh.run(steps=200, progress=False)
    assert a["plant.y"].tobytes() == b["plant.y"].tobytes()


def test_unknown_parameters_and_wrong_widths_are_refused_naming_them(tmp_path):
    sim = _loop().compile()
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"pid.kp": [1.0], "pid.kq": [2.0], "ref.amplitude": [0.1], "nope.x": [1.0]}))
    with pytest.raises(DiagramError, match=r"unknown parameters \['pid.kq', 'nope.x'\].*wrong widths: ref.amplitude "
                                           r"holds 2 values, the file gives 1"):
        sim.load_params(path)
    assert sim.get_param("pid.kp") == 200.0  # nothing set
    path.write_text(json.dumps({"pid.kp": [1.0], "pid.ki": [{"float": "nan"}]}))
    with pytest.raises(DiagramError, match=r"pid.ki"):
        sim.load_params(path)
    assert sim.get_param("pid.kp") == 200.0  # rolled back


# -- the README says what is tested here ---------------------------------------------------------


def _readme() -> str:
    from pathlib import Path

    return (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")


def test_the_readme_lists_the_blocks_that_serialise():
    import re

    section = _readme().split("<!-- serialisable:start -->")[1].split("<!-- serialisable:end -->")[0]
    assert tuple(re.findall(r"`(\w+)`", section)) == SERIALISABLE


def test_the_readme_example_saves_loads_draws_and_tunes(tmp_path, monkeypatch):
    import re
    import runpy

    import matplotlib

    matplotlib.use("Agg")
    code = re.search(r"<!-- tested: seeing-and-saving -->\n```python\n(.*?)\n```", _readme(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    script = tmp_path / "readme_seeing_and_saving.py"
    script.write_text(code + "\n", encoding="utf-8")
    ns = runpy.run_path(str(script), run_name=script.stem)
    assert "<svg" in (tmp_path / "speed_loop.svg").read_text()
    saved = tomllib.loads((tmp_path / "speed_loop.toml").read_text())
    assert saved["blocks"]["pid"] == {"class": "palpate.blocks.control:PID",
                                      "args": {"kp": 4.0, "ki": 20.0, "upper": 10.0}}
    assert json.loads((tmp_path / "tuned.json").read_text())["pid.kp"] == [6.0]
    plain = ns["d"].compile()
    plain.set_param("pid.kp", 6.0)
    assert ns["res"]["motor.y"].tobytes() == plain.run(duration=1.0, progress=False)["motor.y"].tobytes()


def test_every_catalogued_block_is_in_the_round_trip():
    """A new block joins :func:`_factories` (arguments away from its defaults) and the README's list."""
    from palpate.blocks import Block
    from palpate.diagrams.catalogue import public_blocks

    missing = sorted(cls.__name__ for _, cls in public_blocks()
                     if issubclass(cls, Block) and cls.__name__ not in SERIALISABLE)  # (a Machine goes in a StateMachine)
    assert not missing, f"add these to _factories and SERIALISABLE in {__file__} and to the README's list: {missing}"


def test_the_papers_palpation_diagram_round_trips_bit_for_bit(tmp_path):
    """The rig (robot, tissue with its maps, sensor chain) around the palpation controller (a StateMachine,
    the impedance estimator): saved, loaded, compiled, run."""
    from palpate.diagrams.exploration.palpation import palpation_diagram
    from palpate.diagrams.exploration.stiffness_map import phantom_tissue

    d = palpation_diagram(phantom_tissue())
    signals = ["rig.p", "rig.f_sensed", "rig.ctrl.sm.mode", "rig.ctrl.est.K"]
    want = d.compile(log=signals).run(steps=300, progress=False)
    again = Diagram.load(d.save(tmp_path / "palpation.toml"))
    assert again.to_dict() == d.to_dict()
    got = again.compile(log=signals).run(steps=300, progress=False)
    for signal in signals:
        assert got[signal].tobytes() == want[signal].tobytes(), signal


def test_the_fissure_phantoms_tissue_saves_with_its_cleft_friction_by_name(tmp_path):
    from palpate.blocks.testing import run_block
    from palpate.plants import Tissue
    from palpate.plants.phantoms import kidney_fissure

    fissure = kidney_fissure(spacing=1e-3)
    tissue = Tissue(fissure.surface, fissure.stiffness, clefts=(fissure.cleft,), friction=0.1)
    d = Diagram(dt=DT, name="fissure")
    d.add("tissue", tissue)
    d.export_input("p", "tissue.p", width=3)
    d.export_input("v", "tissue.v", width=3)
    cleft = d.to_dict()["blocks"]["tissue"]["args"]["clefts"][0]
    assert cleft["args"]["friction"] == {"callable": "palpate.plants.phantoms:fissure_friction"}
    again = Diagram.load(d.save(tmp_path / "fissure.json")).blocks["tissue"]
    centre = fissure.cleft.points[160]
    inputs = {"p": np.array([[centre[0], centre[1], -2e-4]]) + np.linspace(0, 1e-3, STEPS)[:, None] * [1, 0, 0],
              "v": np.zeros((STEPS, 3))}
    want, got = (run_block(t, inputs, steps=STEPS, dt=DT, jit=False) for t in (tissue, again))
    assert got.params.tobytes() == want.params.tobytes()
    for port, value in want.outputs.items():
        assert got.outputs[port].tobytes() == value.tobytes(), port


def test_a_pickled_block_keeps_its_arguments_unless_they_do_not_pickle():
    import pickle

    from palpate.blocks import PID
    from palpate.blocks.arguments import recorded_arguments
    from palpate.plants.cleft import Cleft
    from palpate.diagrams.files import Unsaveable, encode

    assert recorded_arguments(pickle.loads(pickle.dumps(PID(kp=3.0, upper=INF)))) == {"kp": 3.0, "upper": INF}
    mu = 0.2

    def local_friction(x, y):
        return mu + 0.0 * x

    cleft = pickle.loads(pickle.dumps(Cleft([[0.0, 0.0], [0.01, 0.0]], 1e-3, 400.0, friction=local_friction)))
    assert cleft.friction.tolist() == [0.2, 0.2]  # the object pickles; its constructor call does not
    with pytest.raises(Unsaveable, match=r"c: a Cleft: its constructor arguments did not survive pickling"):
        encode(cleft, "c")


def test_a_file_makes_only_blocks_and_recorded_objects(tmp_path):
    from palpate.blocks import Constant

    d = Diagram(dt=1e-3)
    d.add("c", Constant(1.0))
    data = d.to_dict()
    data["blocks"]["c"] = {"class": "pathlib:Path", "args": {}}
    with pytest.raises(DiagramError, match=r"pathlib:Path is not a Block class"):
        Diagram.from_dict(data)
    data["blocks"]["c"] = {"class": "palpate.blocks.sources:Constant", "args": {"value": {"object": "os:system",
                                                                                         "args": {}}}}
    with pytest.raises(DiagramError, match=r"os:system is not a class that records its arguments"):
        Diagram.from_dict(data)
