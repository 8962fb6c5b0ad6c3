"""Engine v3 (issue 28): the specialized loop at any size, in segments above ``SEGMENT_BLOCKS`` blocks.

Every trajectory is compared bit for bit with the shared table loop's (the reference the
specialized loop replaces), over every signal and the final state; the stop, the finite
check and a raising kernel must name the same block and tick as the table loop does.
"""

import numpy as np
import pytest
from numba import njit

from palpate.blocks import (
    PID, Block, Chirp, DeadZone, Decimate, Delay, DiscreteStateSpace, DiscreteTransferFunction, FirstOrderLowPass,
    Gain, MovingAverage, Mux, Demux, Playback, Product, Quantizer, RateLimiter, Saturation, Sine, Step, Sum,
    UnitDelay, WhiteNoise,
)
from palpate.diagrams import Diagram, SimulationError
from palpate.diagrams.codegen import SEGMENT_BLOCKS

def _segmented(sim) -> bool:
    return "outputs_1" in sim._loop.py_func.__globals__


def _chain(n: int):
    """``n`` blocks: a Sine, then low-pass, gain, sum and slow-delay blocks in turn; from 3 blocks on, the
    first Sum subtracts a UnitDelay of the last block (its update runs after the log: a late update)."""
    d = Diagram(dt=1e-3)
    d.add("src", Sine(amplitude=1.0, frequency=3.0))
    feedback = n >= 3
    if feedback:
        d.add("fb", UnitDelay())
    prev = "src.y"
    for i in range(n - 1 - feedback):
        block = (FirstOrderLowPass(cutoff=20.0 + i % 5), Gain(0.97), Sum("+-"), UnitDelay(rate=3, offset=i % 3))[i % 4]
        d.add(f"b{i}", block)
        if isinstance(block, Sum):
            d.connect(prev, f"b{i}.u1")
            d.connect("fb.y" if feedback and i == 2 else "src.y", f"b{i}.u2")
        else:
            d.connect(prev, f"b{i}.u")
        prev = f"b{i}.y"
    if feedback:
        d.connect(prev, "fb.u")
    return d


def _same_run(build, steps: int, **run):
    """Both loops from ``build()``, run ``steps`` ticks (twice, to cross a call boundary), every signal logged."""
    table = build().compile(log="all", progress=False)
    special = build().compile(log="all", specialize=True, progress=False)
    assert special.specialized and not table.specialized
    for part in (steps // 3, steps - steps // 3):
        a, b = table.run(steps=part, **run), special.run(steps=part, **run)
        assert a.stopped_by == b.stopped_by and len(a) == len(b)
        for name in table.signals:
            np.testing.assert_array_equal(b[name], a[name], err_msg=name)
    np.testing.assert_array_equal(special.X, table.X)
    np.testing.assert_array_equal(special.S, table.S)
    return table, special


@pytest.mark.parametrize("n", [1, SEGMENT_BLOCKS, SEGMENT_BLOCKS + 1, 200])
def test_a_chain_of_n_blocks_specialized_equals_the_table_loop_bit_for_bit(n):
    table, special = _same_run(lambda: _chain(n), 600)
    assert len(special.layout.blocks) == n
    assert _segmented(special) == (n > SEGMENT_BLOCKS)
    assert special._stacked
    for _ in range(5):  # step() runs the same loop one tick at a time
        table.step()
        special.step()
    np.testing.assert_array_equal(special.S, table.S)
    np.testing.assert_array_equal(special.X, table.X)


def _mixed(cells: int = 4):
    """Sources, arithmetic, nonlinear, filters, LTI, control and routing blocks, multirate, with a feedback
    loop through a delay (a late update) and a Playback that stops the run; ``cells`` x 16 blocks + 7."""
    d = Diagram(dt=1e-3)
    d.add("ref", Sine(amplitude=0.5, frequency=2.0))
    d.add("sweep", Chirp(amplitude=0.2, f0=1.0, f1=30.0, duration=1.0))
    d.add("bias", Step(time=0.05, final=0.1))
    d.add("noise", WhiteNoise(0.01, seed=7))
    d.add("end", Playback(np.linspace(0.0, 1.0, 500), at_end="stop"))
    d.add("fb", UnitDelay())
    d.add("mix", Sum("+-"))
    d.connect("ref.y", "mix.u1")
    d.connect("fb.y", "mix.u2")
    prev = "mix.y"
    for c in range(cells):
        blocks = {
            "sat": Saturation(-2.0, 2.0), "lp": FirstOrderLowPass(cutoff=15.0), "tf":
            DiscreteTransferFunction([0.2, 0.1], [1.0, -0.7]), "ss":
            DiscreteStateSpace([[0.9, 0.05], [-0.05, 0.9]], [[0.0], [0.1]], [[1.0, 0.0]]), "err": Sum("+-"),
            "pid": PID(kp=0.5, ki=2.0, kd=0.01, derivative_filter=50.0, lower=-3.0, upper=3.0),
            "prod": Product(2), "ma": MovingAverage(5), "dz": DeadZone(-0.001, 0.001), "q": Quantizer(1e-5),
            "rl": RateLimiter(rising=100.0, falling=-100.0), "hold": UnitDelay(rate=3, offset=c % 3),
            "dec": Decimate(2), "mux": Mux([1, 1]), "demux": Demux([1, 1]), "delay": Delay(3),
        }
        for name, block in blocks.items():
            d.add(f"{name}{c}", block)
        wires = [(prev, "sat.u"), ("sat.y", "lp.u"), ("lp.y", "tf.u"), ("tf.y", "ss.u"), ("ss.y", "err.u2"),
                 ("err.y", "pid.u"), ("pid.y", "prod.u1"), ("ma.y", "dz.u"), ("dz.y", "q.u"), ("q.y", "rl.u"),
                 ("rl.y", "hold.u"), ("hold.y", "dec.u"), ("dec.y", "mux.u1"), ("lp.y", "mux.u2"),
                 ("mux.y", "demux.u"), ("demux.y1", "delay.u"), ("prod.y", "ma.u")]
        for source, sink in wires:
            d.connect(source if source == prev else f"{source.split('.')[0]}{c}.{source.split('.')[1]}",
                      f"{sink.split('.')[0]}{c}.{sink.split('.')[1]}")
        d.connect(("ref.y", "sweep.y", "bias.y", "noise.y")[c % 4], f"err{c}.u1")
        d.connect("sweep.y" if c % 2 else "noise.y", f"prod{c}.u2")
        prev = f"delay{c}.y"
    d.connect(prev, "fb.u")
    return d


def test_a_mixed_kind_multirate_diagram_in_segments_equals_the_table_loop_and_stops_alike():
    table, special = _same_run(_mixed, 700)
    assert _segmented(special) and len(special.layout.kinds) >= 15
    assert special.layout.late.size >= 1
    assert table.stopped_by == special.stopped_by == "end"
    assert table.k == special.k == 500


@njit(cache=True)
def _stopper_output(k, x, u, p, y):
    y[0] = x[0]


@njit(cache=True)
def _stopper_update(k, x, u, p):
    x[0] = u[0]
    return 1 if k == 5 else 0


class Stopper(Block):
    """``y[k] = u[k-1]`` (no feedthrough); asks to stop at tick 5."""

    output = staticmethod(_stopper_output)
    update = staticmethod(_stopper_update)
    can_stop = True

    def __init__(self):
        super().__init__()
        self.declare_input("u", 1)
        self.declare_output("y", 1)
        self.declare_state("x", [0.0])
        self.declare_no_feedthrough()


def _two_stoppers(filler: int):
    """``early`` (scheduled first, its input computed later: a late update) and ``later`` (an inline update,
    ``filler`` blocks further on) both ask to stop at tick 5."""
    d = Diagram(dt=1e-3)
    d.add("early", Stopper())
    prev = "early.y"
    for i in range(filler):
        d.add(f"g{i}", Gain(1.0))
        d.connect(prev, f"g{i}.u")
        prev = f"g{i}.y"
    d.add("later", Stopper())
    d.connect(prev, "later.u")
    d.connect("later.y", "early.u")
    return d


@pytest.mark.parametrize("filler", [3, SEGMENT_BLOCKS + 2])
def test_the_last_block_to_stop_in_a_tick_is_named_whatever_the_segments(filler):
    table = _two_stoppers(filler).compile(log="all", progress=False)
    special = _two_stoppers(filler).compile(log="all", specialize=True, progress=False)
    assert _segmented(special) == (filler + 2 > SEGMENT_BLOCKS)
    a, b = table.run(steps=30), special.run(steps=30)
    assert a.stopped_by == b.stopped_by == "early"   # the late update runs last in the tick
    assert len(a) == len(b) == 6 and table.k == special.k == 6
    np.testing.assert_array_equal(special.X, table.X)


@njit(cache=True)
def _trouble_output(k, x, u, p, y):
    if k == p[0]:
        raise ValueError("deliberate failure")
    y[0] = u[0] + (np.inf if k >= p[1] else 0.0)


class TroubleAt(Block):
    """``y = u``, infinite from tick ``infinite_at`` on; raises at tick ``raise_at``."""

    output = staticmethod(_trouble_output)

    def __init__(self, raise_at: float, infinite_at: float):
        super().__init__()
        self.declare_input("u", 1)
        self.declare_output("y", 1)
        self.declare_param("raise_at", raise_at)
        self.declare_param("infinite_at", infinite_at)


def _troubled():
    """A chain of more than one segment, with the trouble in the last one."""
    d = _chain(SEGMENT_BLOCKS + 8)
    d.add("bad", TroubleAt(raise_at=-1.0, infinite_at=40.0))
    d.connect(f"b{SEGMENT_BLOCKS + 4}.y", "bad.u")
    return d


def test_a_non_finite_output_or_a_raise_in_a_later_segment_names_the_same_block_and_tick():
    sims = [_troubled().compile(log=None, specialize=s, progress=False) for s in (False, True)]
    assert _segmented(sims[1]) and sims[1].layout.blocks[-1].name == "bad"
    non_finite, raised = [], []
    for sim in sims:
        with pytest.raises(SimulationError) as err:
            sim.run(steps=100)
        non_finite.append(str(err.value))
        sim.reset()
        sim.set_param("bad.raise_at", 7.0)
        sim.set_param("bad.infinite_at", 1e9)
        with pytest.raises(SimulationError, match="deliberate failure") as err:
            sim.run(steps=20)
        raised.append(str(err.value))
    assert non_finite[0] == non_finite[1] and "'bad'" in non_finite[0] and "tick 40" in non_finite[0]
    assert raised[0] == raised[1] and "tick 7" in raised[0]
    np.testing.assert_array_equal(sims[1].X, sims[0].X)
    np.testing.assert_array_equal(sims[1].S, sims[0].S)


def test_a_specialized_loop_that_does_not_compile_raises_instead_of_running_the_table_loop(monkeypatch):
    """The replay meant for a kernel's exception once hid a failed compile, retried at every call."""
    from palpate.diagrams import codegen

    real = codegen.generate_specialized_source
    monkeypatch.setattr(codegen, "generate_specialized_source",
                        lambda layout, check=False: real(layout, check).replace("    row = status[1]",
                                                                                "    row = status[1] + no_such_name"))
    with pytest.raises(Exception, match="no_such_name"):
        _chain(4).compile(log=None, specialize=True, progress=False)


@njit(cache=True)
def _reach_output(k, x, u, p, y):
    y[0] = u[int(p[0])] if k >= 3 else u[0]


class ReachOut(Block):
    """``y = u[index]`` from tick 3 on: outside ``u`` for an index >= its width."""

    output = staticmethod(_reach_output)

    def __init__(self, index: float):
        super().__init__()
        self.declare_input("u", 1)
        self.declare_output("y", 1)
        self.declare_param("index", index)


def test_compile_check_names_the_block_indexing_outside_its_slice_in_a_later_segment():
    def build():
        d = _chain(SEGMENT_BLOCKS + 2)
        d.add("reach", ReachOut(index=4.0))
        d.connect(f"b{SEGMENT_BLOCKS - 2}.y", "reach.u")
        return d

    messages = []
    for specialize in (False, True):
        sim = build().compile(log=None, specialize=specialize, check=True, progress=False)
        assert _segmented(sim) == specialize
        with pytest.raises(SimulationError, match="'reach' \\(ReachOut\\) indexed outside") as err:
            sim.run(steps=10)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "tick 3" in messages[0]
