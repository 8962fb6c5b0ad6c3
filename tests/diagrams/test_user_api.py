"""What a user touches first: feedthrough declarations, state and parameter names, plots by unit, Bode in Hz."""

import warnings

import control
import matplotlib
import numpy as np
import pytest
from numba import njit

from palpate.blocks import Block, Constant, Gain, Sine, UnitDelay
from palpate.diagrams import Diagram, DiagramError
from palpate.diagrams.analysis import margins

matplotlib.use("Agg")


@njit(cache=True)
def _copy_output(k, x, u, p, y):
    y[0] = x[0]


@njit(cache=True)
def _copy_update(k, x, u, p):
    x[0] = u[0]


class _Delay(Block):
    output = staticmethod(_copy_output)
    update = staticmethod(_copy_update)

    def __init__(self, spelling):
        super().__init__()
        self.declare_input("u", 1)
        self.declare_output("y", 1)
        self.declare_state("x", [0.0])
        spelling(self)


def _loop_through(block):
    d = Diagram(dt=1.0)
    d.add("g", Gain(0.5))
    d.add("b", block)
    d.connect("g.y", "b.u")
    d.connect("b.y", "g.u")
    return d


def test_no_feedthrough_breaks_a_loop_and_direct_feedthrough_does_not():
    _loop_through(_Delay(lambda b: b.declare_no_feedthrough())).compile()
    with pytest.raises(DiagramError, match=r"algebraic loop"):
        _loop_through(_Delay(lambda b: b.declare_direct_feedthrough(("u", "y")))).compile()


def test_direct_feedthrough_needs_a_pair_and_names_unknown_ports():
    with pytest.raises(ValueError, match="declare_no_feedthrough"):
        _Delay(lambda b: b.declare_direct_feedthrough())
    with pytest.raises(ValueError, match=r"unknown input 'v'; inputs: \['u'\]"):
        _Delay(lambda b: b.declare_direct_feedthrough(("v", "y")))
    with pytest.raises(ValueError, match=r"\(input name, output name\)"):
        _Delay(lambda b: b.declare_direct_feedthrough("u"))


def test_the_old_spelling_is_gone_in_0_4():
    assert not hasattr(Block, "declare_feedthrough")


def test_the_library_uses_the_new_spelling():
    from palpate.blocks import PID, MovingAverage, StateSpace
    from palpate.plants import CartesianRobot, ForceSensor

    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        for make in (lambda: PID(kp=1.0), lambda: MovingAverage(3), lambda: UnitDelay(),
                     lambda: StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), lambda: CartesianRobot(mass=1.0), ForceSensor):
            make()
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    callers = [str(f.relative_to(root)) for folder in ("blocks", "plants", "diagrams", "examples")
               for f in (root / folder).rglob("*.py")
               if ".declare_feedthrough(" in f.read_text() and f.name != "base.py"]
    assert not callers, f"still calling the deprecated declare_feedthrough: {callers}"


def _two_block_sim():
    d = Diagram(dt=0.1)
    d.add("src", Sine(amplitude=[1.0, 2.0], frequency=1.0))
    d.add("delay", UnitDelay(initial=[0.5, 0.25]))
    d.connect("src.y", "delay.u")
    return d.compile()


def test_states_and_parameters_share_one_naming():
    sim = _two_block_sim()
    assert "delay.x" in sim.states and "src.amplitude" in sim.params
    np.testing.assert_array_equal(sim.get_state("delay.x"), [0.5, 0.25])
    np.testing.assert_array_equal(sim.get_state("delay")["x"], [0.5, 0.25])
    np.testing.assert_array_equal(sim.get_param("src.amplitude"), [1.0, 2.0])
    assert set(sim.get_param("src")) >= {"amplitude", "frequency"}
    sim.set_state("delay.x", [3.0, 4.0])
    out = sim.run(steps=1)
    np.testing.assert_array_equal(out["delay.y"][0], [3.0, 4.0])
    sim.reset()
    np.testing.assert_array_equal(sim.get_state("delay.x"), [0.5, 0.25])


def test_state_names_are_checked_like_parameter_names():
    sim = _two_block_sim()
    with pytest.raises(DiagramError, match=r"block 'delay' has no state 'y'; states: \['x'\]"):
        sim.get_state("delay.y")
    with pytest.raises(DiagramError, match=r"unknown block in 'nope.x'"):
        sim.set_state("nope.x", 1.0)
    with pytest.raises(ValueError, match=r"state 'delay.x' must have shape \(2,\)"):
        sim.set_state("delay.x", [1.0, 2.0, 3.0])


def _mixed_units_results():
    from palpate.plants import CartesianRobot

    d = Diagram(dt=1e-3)
    d.add("push", Constant([0.1, 0.0, 0.0]))
    d.add("none", Constant([0.0, 0.0, 0.0]))
    d.add("robot", CartesianRobot(mass=2.0))
    d.connect("push.y", "robot.f")
    d.connect("none.y", "robot.f_ext")
    return d.compile().run(steps=200)


def test_results_plot_one_axis_per_unit():
    res = _mixed_units_results()
    assert res.unit("robot.p") == "m" and res.unit("robot.v") == "m/s" and res.unit("push.y") is None
    fig = res.plot("robot.p", "robot.v", "push.y", units={"push.y": "N"}, labels={"robot.p": "position"})
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["[m]", "[m/s]", "[N]"]
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["position[0]", "position[1]", "position[2]"]
    np.testing.assert_array_equal(fig.axes[1].get_lines()[0].get_ydata(), res["robot.v"][:, 0])
    assert fig.axes[-1].get_xlabel() == "time [s]"


def test_results_plot_on_given_axes():
    import matplotlib.pyplot as plt

    res = _mixed_units_results()
    fig, ax = plt.subplots()
    assert res.plot("robot.p", ax=ax, ylabel="position [m]") is fig
    assert ax.get_ylabel() == "position [m]"
    with pytest.raises(DiagramError, match=r"2 units need 2 axes, got 1"):
        res.plot("robot.p", "robot.v", ax=ax)
    with pytest.raises(DiagramError, match=r"not plotted: \['robot.v'\]"):
        res.plot("robot.p", units={"robot.v": "m/s"})


def test_margins_plot_is_in_hz_like_the_crossovers():
    import matplotlib.pyplot as plt

    L = control.tf([0.05, 0.04], [1.0, -1.6, 0.64], 0.01)
    m = margins(L)
    plt.figure()
    m.plot()
    fig = plt.gcf()
    assert "Hz" in fig.axes[-1].get_xlabel()
    verticals = {round(float(line.get_xdata()[0]), 6) for ax in fig.axes for line in ax.get_lines()
                 if len(line.get_xdata()) == 2 and line.get_xdata()[0] == line.get_xdata()[1]}
    assert round(m.gain_crossover_hz, 6) in verticals
    curve = fig.axes[0].get_lines()[0].get_xdata()
    assert curve.max() <= 0.5 / 0.01 * (1 + 1e-9), "a discrete loop's curve ends at Nyquist, in Hz"
