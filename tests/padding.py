"""Idle blocks that give every diagram of a test group the same set of block kinds.

The compiled loop is generated per set of kinds, so a group of test files whose
diagrams all carry the same idle blocks shares one compile (disk-cached)
instead of compiling one loop per combination of kinds. The idle blocks are
named ``pad_*``, are fed by one ``pad_src`` Playback and connect to nothing
under test.
"""

import numpy as np

from palpate.blocks import (
    PID, Chirp, ComputedTorque, Constant, Decimate, DiscreteIntegrator, DiscreteStateSpace,
    DiscreteTransferFunction, FirstOrderLowPass, Gain, MovingAverage, Mux, Playback, Product, Saturation,
    Selector, Sine, Step, Sum, UnitDelay,
)
from palpate.plants import CartesianRobot, ForceSensor

#: group -> (width of the padding source, the idle blocks' factories)
GROUPS = {
    # tests/blocks/test_{sources,math,routing}.py
    "sources": (1, lambda: {
        "pad_const": Constant(0.0), "pad_step": Step(), "pad_sine": Sine(), "pad_chirp": Chirp(),
        "pad_prod": Product(2), "pad_sat": Saturation(0.0, 1.0), "pad_mux": Mux(1), "pad_sel": Selector([0]),
        "pad_gain": Gain(1.0), "pad_mgain": Gain([[1.0]]), "pad_sum": Sum("++"),
    }),
    # tests/blocks/test_{filters,lti,control}.py
    "linear": (1, lambda: {
        "pad_delay": UnitDelay(), "pad_lp": FirstOrderLowPass(1.0), "pad_ma": MovingAverage(2),
        "pad_dec": Decimate(2), "pad_ss": DiscreteStateSpace(0.5, 1.0, 1.0),
        "pad_tf": DiscreteTransferFunction([1.0], [1.0]), "pad_pid": PID(), "pad_int": DiscreteIntegrator(),
        "pad_sum": Sum("++"),
    }),
    # tests/plants/test_{robot,sensor}.py, tests/blocks/test_computed_torque.py
    "plants": (3, lambda: {
        "pad_const": Constant(np.zeros(3)), "pad_sine": Sine(np.zeros(3)),
        "pad_robot": CartesianRobot(1.0), "pad_ct": ComputedTorque(1.0, 1.0, 1.0, rate=1),
        "pad_sensor": ForceSensor(rate=1), "pad_ma": MovingAverage(2), "pad_dec": Decimate(2),
    }),
}


def pad(d, group: str):
    """Add the group's idle blocks to diagram ``d``; returns ``d``."""
    width, factories = GROUPS[group]
    d.add("pad_src", Playback(np.zeros((1, width))))
    for name, block in factories().items():
        d.add(name, block)
        for port in block.inputs:
            d.connect("pad_src.y", f"{name}.{port}")
    return d


def run_block(block, u, group: str, dt: float, steps=None):
    """Play ``u`` (rows = ticks) into ``block.u`` in a diagram padded to ``group``.

    Returns (``y`` of shape (ticks, width), the simulator).
    """
    from palpate.diagrams import Diagram

    u = np.asarray(u, dtype=float)
    u = u.reshape(len(u), -1)
    d = Diagram(dt)
    d.add("src", Playback(u))
    d.add("b", block)
    d.connect("src.y", "b.u")
    sim = pad(d, group).compile(log=["b.y"])
    res = sim.run(steps=len(u) if steps is None else steps)
    return res["b.y"], sim


def diagram(dt: float, group: str):
    """A new diagram of base period ``dt`` padded to ``group``'s block kinds."""
    from palpate.diagrams import Diagram

    return pad(Diagram(dt), group)


def play(block, datasets, group: str, dt: float, steps=None, name: str = "b", check_finite=None, **compile_kw):
    """Play each array of ``datasets`` (rows = ticks) through a Playback into ``block``'s inputs.

    datasets: a list in input order, or ``{input: rows}``; empty for a source. steps: default the
    longest dataset; check_finite: as ``run``'s (False for data that holds infinities on purpose).
    Returns (simulator, results) of the diagram padded to ``group``.
    """
    d = diagram(dt, group)
    d.add(name, block)
    named = datasets if isinstance(datasets, dict) else dict(zip(block.inputs, datasets))
    for port, data in named.items():
        d.add(f"src_{port}", Playback(data))
        d.connect(f"src_{port}.y", f"{name}.{port}")
    sim = d.compile(**compile_kw)
    if steps is None:
        steps = max(len(np.atleast_1d(x)) for x in named.values())
    return sim, sim.run(steps=steps, check_finite=check_finite)
