"""Units: unit-agnostic blocks pass their input's unit on, so plots of a loop around plants are labelled."""

import numpy as np

from palpate.blocks import PID, Delay, FirstOrderLowPass, Gain, MovingAverage, Sum, Switch, WhiteNoise
from palpate.diagrams import Diagram
from palpate.diagrams.compiler import build_layout
from palpate.plants import ForceSensor


def units_of(d: Diagram) -> dict[str, str | None]:
    layout = build_layout(d)
    return {f"{fb.name}.{n}": port.unit for fb in layout.blocks for n, port in fb.block.outputs.items()}


def test_units_flow_from_the_sensor_through_unit_agnostic_blocks_and_stop_at_a_controller():
    d = Diagram(dt=2e-4)
    d.add("force", WhiteNoise(0.1, seed=1, width=3, unit="N"))
    d.add("sensor", ForceSensor(rate=1))
    d.add("ma", MovingAverage(5))
    d.add("lp", FirstOrderLowPass(50.0))
    d.add("late", Delay(2))
    d.add("gain", Gain(2.0))
    d.add("noise", WhiteNoise(0.01, seed=2, width=3))
    d.add("sum", Sum("++"))
    d.add("sum_unitless", Sum("+-"))
    d.add("choose", Switch(2))
    d.add("pick", WhiteNoise(0.0, seed=3))
    d.add("pid", PID(kp=1.0))
    d.connect("force.y", "sensor.f")
    d.connect("sensor.y", "ma.u")
    d.connect("ma.y", "lp.u")
    d.connect("lp.y", "late.u")
    d.connect("late.y", "gain.u")
    d.connect("gain.y", "sum.u1")
    d.connect("lp.y", "sum.u2")
    d.connect("gain.y", "sum_unitless.u1")
    d.connect("noise.y", "sum_unitless.u2")
    d.connect("sum.y", "choose.u1")
    d.connect("lp.y", "choose.u2")
    d.connect("pick.y", "choose.select")
    d.connect("sum.y", "pid.u")
    units = units_of(d)
    for name in ("sensor.y", "ma.y", "lp.y", "late.y", "gain.y", "sum.y", "choose.y"):
        assert units[name] == "N", name
    assert units["sum_unitless.y"] is None          # its inputs disagree (N and none)
    assert units["pid.y"] is None                   # a controller's output is not its error's unit
    assert d.blocks["ma"].outputs["y"].unit is None  # the user's block is unchanged


def test_the_plot_labels_the_axis_with_the_passed_unit():
    import matplotlib

    matplotlib.use("Agg")
    d = Diagram(dt=0.01)
    d.add("f", WhiteNoise(1.0, seed=0, unit="N"))
    d.add("g", Gain(3.0))
    d.connect("f.y", "g.u")
    res = d.compile(log=["g.y"]).run(steps=5)
    assert res.unit("g.y") == "N"
    fig = res.plot("g.y")
    assert fig.axes[0].get_ylabel() == "[N]"
