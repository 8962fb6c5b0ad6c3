"""Guards that refuse a run before any work, the resume rule after a failure, and the finite-value check."""

import numpy as np
import pytest
from numba import njit

from palpate.blocks import Block, Chirp, Constant, DiscreteIntegrator, Gain, Product, Sine, Step, Sum, UnitDelay
from palpate.blocks.base import MAX_WIDTH
from palpate.diagrams import Diagram, DiagramError, SimulationError
from palpate.diagrams import runtime


@njit(cache=True)
def _fail_at_7_update(k, x, u, p):
    if k == 7:
        raise ValueError("deliberate failure")


class _FailAtTick7(Block):
    update = staticmethod(_fail_at_7_update)

    def __init__(self):
        super().__init__()
        self.declare_input("u", 1)


def _integrator_then_failure():
    d = Diagram(dt=1e-3)
    d.add("one", Constant(1.0))
    d.add("int", DiscreteIntegrator(method="forward", width=1))
    d.add("fail", _FailAtTick7())
    d.connect("one.y", "int.u")
    d.connect("int.y", "fail.u")
    return d.compile()


@pytest.mark.parametrize("how", ["run", "step"])
def test_after_a_failed_tick_the_simulator_refuses_to_go_on_until_reset(how):
    sim = _integrator_then_failure()
    with pytest.raises(SimulationError, match="deliberate failure"):
        if how == "run":
            sim.run(steps=100)
        else:
            for _ in range(100):
                sim.step()
    for again in (lambda: sim.run(steps=1), sim.step):
        with pytest.raises(SimulationError, match=r"failed at tick 7.*call reset\(\) first"):
            again()
    sim.reset()
    res = sim.run(steps=7)
    np.testing.assert_allclose(res["int.y"][:, 0], 1e-3 * np.arange(7), rtol=0, atol=1e-15)


def test_run_size_is_refused_before_any_work():
    d = Diagram(dt=1e-3)
    d.add("c", Constant(1.0))
    sim = d.compile()
    with pytest.raises(DiagramError, match=r"more than one run takes \(MAX_STEPS"):
        sim.run(steps=10**20)
    with pytest.raises(DiagramError, match=r"duration=1e\+12 s is 1e\+15 ticks"):
        sim.run(duration=1e12)
    tiny = Diagram(dt=1e-300)
    tiny.add("c", Constant(1.0))
    with pytest.raises(DiagramError, match="MAX_STEPS"):
        tiny.compile().run(duration=1.0)
    with pytest.raises(DiagramError, match="duration must be"):
        sim.run(duration=True)
    assert sim.k == 0


def test_a_log_larger_than_memory_is_refused_with_the_remedies(monkeypatch):
    d = Diagram(dt=1e-3)
    d.add("c", Constant(np.ones(100)))
    sim = d.compile()
    monkeypatch.setattr(runtime, "available_memory", lambda: 64 * 2**20)
    with pytest.raises(DiagramError, match=r"log fewer signals \(log=\[.*log_every=\d+\)") as err:
        sim.run(steps=1_000_000)
    assert "762.9 MiB" in str(err.value)
    assert len(sim.run(steps=1_000_000, log=None)) == 0
    assert len(sim.run(steps=1_000_000, log_every=100)) == 10_000


def test_log_every_is_a_bounded_integer():
    d = Diagram(dt=1e-3)
    d.add("c", Constant(1.0))
    for bad in (10**30, 0, True, 2.0):
        with pytest.raises(DiagramError, match="log_every must be a positive integer"):
            d.compile(log_every=bad)
    sim = d.compile()
    with pytest.raises(DiagramError, match="log_every"):
        sim.run(steps=1, log_every=10**30)


def test_booleans_are_not_numbers_for_periods_rates_and_widths():
    with pytest.raises(DiagramError, match="dt must be a positive number"):
        Diagram(dt=True)
    with pytest.raises(ValueError, match="sample_time"):
        Constant(1.0, sample_time=True)
    with pytest.raises(ValueError, match="rate"):
        Constant(1.0, rate=True)
    with pytest.raises(ValueError, match=rf"width of input 'u' must be an integer from 0 to {MAX_WIDTH}"):
        _WideBlock(10**10)


class _WideBlock(Block):
    def __init__(self, width):
        super().__init__()
        self.declare_input("u", width)


def test_non_finite_gains_and_frequencies_are_refused_here_and_in_set_param():
    with pytest.raises(ValueError, match=r"Sine frequency must be finite"):
        Sine(frequency=np.inf)
    with pytest.raises(ValueError, match=r"Gain gain must be finite"):
        Gain(np.inf)
    with pytest.raises(ValueError, match=r"Chirp f1 must be finite"):
        Chirp(f1=-np.inf)
    with pytest.raises(ValueError, match=r"Step time must be finite"):
        Step(time=np.inf)
    d = Diagram(dt=1e-3)
    d.add("s", Sine(frequency=2.0))
    d.add("g", Gain(2.0))
    d.connect("s.y", "g.u")
    sim = d.compile()
    with pytest.raises(ValueError, match=r"parameter 'g.gain' must be finite"):
        sim.set_param("g.gain", np.inf)
    np.testing.assert_array_equal(sim.get_param("g.gain"), 2.0)


def _division_by_a_step():
    d = Diagram(dt=1e-3)
    d.add("one", Constant(1.0))
    d.add("den", Step(initial=1.0, final=0.0, time=1.0))        # 1, then exactly 0 from t = 1 s
    d.add("s", Sine(amplitude=1.0, frequency=1.0))
    d.add("q", Product("*/"))
    d.add("g", Gain(3.0))
    d.add("sum", Product("**"))
    d.connect("one.y", "q.u1")
    d.connect("den.y", "q.u2")
    d.connect("q.y", "g.u")
    d.connect("g.y", "sum.u1")
    d.connect("s.y", "sum.u2")
    return d.compile()


@pytest.mark.parametrize("log", ["all", ["s.y"]])
def test_check_finite_names_the_first_block_and_tick_and_keeps_the_results(log):
    sim = _division_by_a_step()
    with pytest.raises(SimulationError, match=r"block 'q' output 'y' went non-finite at tick 1000 \(t = 1 s\)") as err:
        sim.run(steps=200_000, check_finite=True, log=log)
    res = err.value.result
    assert not res.complete
    assert res.k[-1] == 1000 and sim.k == 1001
    np.testing.assert_allclose(res["s.y"][:, 0], np.sin(2 * np.pi * 1e-3 * np.arange(1001)), atol=1e-12)
    if log == "all":
        assert np.isfinite(res["g.y"][:-1]).all() and np.isinf(res["g.y"][-1]).all()


def test_a_value_non_finite_for_one_logged_tick_is_caught():
    d = Diagram(dt=1e-3)
    d.add("one", Constant(1.0))
    d.add("s", Sine(amplitude=1.0, frequency=1.0))                 # exactly 0 at tick 0 only
    d.add("q", Product("*/"))
    d.connect("one.y", "q.u1")
    d.connect("s.y", "q.u2")
    with pytest.raises(SimulationError, match=r"block 'q' output 'y' went non-finite at tick 0 "):
        d.compile().run(steps=10, check_finite=True)


def test_the_check_is_on_by_default_and_check_finite_false_turns_it_off(monkeypatch):
    sim = _division_by_a_step()
    res = sim.run(steps=1500, check_finite=False)
    assert np.isinf(res["q.y"][1000:]).all()
    sim.reset()
    with pytest.raises(SimulationError, match=r"block 'q' output 'y' went non-finite at tick 1000 "):
        sim.run(steps=1500, log=None)
    monkeypatch.setenv("PALPATE_CHECK_FINITE", "0")
    sim.reset()
    assert np.isinf(sim.run(steps=1500)["q.y"][1000:]).all()


def _geometric_blow_up():
    """g[k] = 1e10 (1 + g[k-1]) from g[-1] = 0: g[k] > 1e10^(k+1), first infinite at k = 30 (1e310 > 1.8e308)."""
    d = Diagram(dt=1e-3)
    d.add("one", Constant(1.0))
    d.add("s", Sum("++"))
    d.add("g", Gain(1e10))
    d.add("z", UnitDelay())
    d.connect("one.y", "s.u1")
    d.connect("z.y", "s.u2")
    d.connect("s.y", "g.u")
    d.connect("g.y", "z.u")
    return d.compile(progress=False)


def test_check_finite_names_the_same_tick_whatever_log_every():
    first_infinite = next(k for k in range(400) if 10 * (k + 1) > np.log10(np.finfo(float).max))
    sim = _geometric_blow_up()
    for every in (1, 10, 100, 7):
        sim.reset()
        with pytest.raises(SimulationError, match=rf"block 'g' output 'y' went non-finite at tick {first_infinite} "):
            sim.run(steps=5000, log_every=every)
        assert sim.k == first_infinite + 1
    sim.reset()
    with pytest.raises(SimulationError, match=rf"at tick {first_infinite} "):
        sim.run(steps=5000, log=None)


@njit(cache=True)
def _undefined_ratio_output(k, x, u, p, y):
    y[0] = np.inf
    y[1] = u[0]


class _RatioWithUndefinedStart(Block):
    output = staticmethod(_undefined_ratio_output)

    def __init__(self):
        super().__init__()
        self.declare_input("u", 1)
        self.declare_output("ratio", 1, finite=False)
        self.declare_output("y", 1)


def test_outputs_declared_non_finite_by_design_are_not_flagged():
    d = Diagram(dt=1e-3)
    d.add("den", Step(initial=1.0, final=0.0, time=0.5))
    d.add("r", _RatioWithUndefinedStart())
    d.add("one", Constant(1.0))
    d.add("q", Product("*/"))
    d.connect("den.y", "r.u")
    d.connect("one.y", "q.u1")
    d.connect("r.y", "q.u2")
    with pytest.raises(SimulationError, match=r"block 'q' output 'y' went non-finite at tick 500 "):
        d.compile().run(steps=1000, check_finite=True)
