"""A loop specialized to one layout computes exactly what the shared table loop computes."""

import numpy as np
import pytest

from palpate.blocks import Constant, FirstOrderLowPass, MovingAverage, Playback, Sine, UnitDelay
from palpate.diagrams import Diagram

from ..loops import feedback_loop
from .test_runtime import StopWhen, TickCounter, UpdateLog, _closed_loop


def _multirate():
    d = Diagram(dt=0.001)
    d.add("clock", TickCounter())
    d.add("slow", UnitDelay(rate=5))
    d.add("log", UpdateLog(rate=5, offset=2))
    d.add("ma", MovingAverage(7, rate=3))
    d.connect("clock.y", "slow.u")
    d.connect("slow.y", "ma.u")
    return d


def _gathered_loop():
    return feedback_loop(Diagram(dt=0.01), ("a", Sine(amplitude=[1.0, 2.0], frequency=[1.0, 3.0])),
                         {"lp": FirstOrderLowPass(cutoff=4.0), "z": UnitDelay(width=2)}, sum_name="s")


def _stopping():
    d = Diagram(dt=0.01)
    d.add("clock", TickCounter())
    d.add("play", Playback(np.linspace(0.0, 1.0, 30)))
    d.add("stop", StopWhen(threshold=17.0))
    d.connect("clock.y", "stop.u")
    return d


@pytest.mark.parametrize("build", [_closed_loop, _multirate, _gathered_loop, _stopping])
def test_specialized_loop_equals_table_loop(build):
    table = build().compile().run(steps=120)
    special_sim = build().compile(specialize=True)
    assert special_sim.specialized
    special = special_sim.run(steps=120)
    assert table.signals == special.signals
    assert len(table) == len(special)
    assert table.stopped_by == special.stopped_by
    for name in table.signals:
        np.testing.assert_array_equal(special[name], table[name], err_msg=name)


def test_specialized_loop_keeps_parameters_runtime():
    d = Diagram(dt=0.01)
    d.add("c", Constant(1.0))
    d.add("lp", FirstOrderLowPass(cutoff=2.0))
    d.connect("c.y", "lp.u")
    sim = d.compile(specialize=True)
    sim.run(steps=3)
    sim.set_param("c.value", 4.0)
    res = sim.run(steps=2)
    np.testing.assert_array_equal(res["c.y"][:, 0], [4.0, 4.0])
