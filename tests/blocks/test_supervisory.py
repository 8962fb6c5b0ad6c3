"""StateMachine: transitions, timing, latches, outputs and stops on scripted inputs (Playback).

References are hand-worked from the stated semantics (module docstring of
blocks.supervisory): a guard true in the update of tick n moves the machine to
the new mode from tick n + rate on; ``t`` is 0 at a mode's first tick; a
``dwell >= D`` guard makes a mode last exactly ceil(D / T) periods.
"""

import numpy as np
import pytest

from palpate.blocks import Playback
from palpate.blocks.supervisory import Machine, StateMachine
from palpate.diagrams import Diagram

DT = 1e-3


def run_machine(machine, data, steps=None, dt=DT, sm_kw=None, **run_kw):
    d = Diagram(dt=dt)
    d.add("src", Playback(np.asarray(data, dtype=float)))
    sm = StateMachine(machine, **(sm_kw or {}))
    d.add("sm", sm)
    d.connect("src.y", f"sm.{next(iter(machine.inputs))}")
    sim = d.compile()
    res = sim.run(steps=len(data) if steps is None else steps, **run_kw)
    return sm, sim, res


def threshold_machine():
    m = Machine(modes=("wait", "ramp", "hold", "done"), inputs={"f": 1}, outputs={"y": 1},
                registers={"f0": 1}, params={"f_on": 0.2, "slope": 2.0, "hold_for": 0.05}, terminal=("done",))
    f = m.input("f")
    m.transition("wait", "ramp", when=f > m.param("f_on"), latch={"f0": f})
    m.transition("ramp", "hold", when=m.dwell >= 0.1)
    m.transition("hold", "done", when=m.time >= m.param("hold_for"))
    m.output("ramp", y=m.register("f0") + m.param("slope") * m.time)
    m.output("hold", y=-1.0)
    m.output("*", y=7.0)
    return m


def test_threshold_latch_ramp_and_dwell_timing():
    data = np.zeros(1000)
    data[100] = 0.15          # below the threshold: nothing
    data[250:] = 0.3          # crosses at tick 250
    data[251:] = 0.25
    sm, sim, res = run_machine(threshold_machine(), data)
    k = np.arange(len(res))
    mode = res["sm.mode"].ravel()
    # wait until tick 250 inclusive; ramp from tick 251 for exactly 100 ticks (dwell >= 0.1 s)
    assert np.all(mode[k <= 250] == 0)
    assert np.all(mode[(k >= 251) & (k <= 350)] == 1)
    # hold from 351; "time >= 0.05" is true at t = 0.05 (tick 401): hold lasts 51 ticks, done at 402
    assert np.all(mode[(k >= 351) & (k <= 401)] == 2)
    assert res.stopped_by == "sm" and len(res) == 402
    y = res["sm.y"].ravel()
    assert np.all(y[k <= 250] == 7.0)  # the default output
    ramp = (k >= 251) & (k <= 350)
    np.testing.assert_allclose(y[ramp], 0.3 + 2.0 * (k[ramp] - 251) * DT, rtol=0, atol=1e-12)
    assert np.all(y[(k >= 351)] == -1.0)
    assert sim.get_state("sm")["registers"][0] == 0.3
    t_mode = res["sm.t_mode"].ravel()
    np.testing.assert_allclose(t_mode[ramp], (k[ramp] - 251) * DT, atol=1e-12)
    # logged transition data
    assert res["sm.transition"][300, 0] == 0 and res["sm.transition"][360, 0] == 1
    np.testing.assert_allclose(res["sm.t_transition"][300, 0], 0.251)
    assert res["sm.t_transition"][10, 0] == -1.0 and res["sm.n_transitions"][-1, 0] == 2
    np.testing.assert_allclose(sim.get_state("sm")["entry_times"], [0.0, 0.251, 0.351, 0.402])
    timeline = sm.timeline(res.t, res["sm.mode"])
    assert [name for _, name in timeline] == ["wait", "ramp", "hold"]
    np.testing.assert_allclose([t for t, _ in timeline], [0.0, 0.251, 0.351])


def test_param_change_without_recompile_and_reset():
    data = np.r_[np.zeros(100), np.linspace(0.0, 1.0, 901)]  # f = (k - 100) / 900 after tick 100
    _, sim, res = run_machine(threshold_machine(), data, steps=300)
    loop = sim._loop
    first = np.flatnonzero(res["sm.mode"].ravel() == 1)[0]
    # f > 0.2 first at k with (k - 100)/900 > 0.2: k = 281; the ramp starts at 282
    assert first == 282
    sim.set_param("sm.f_on", 0.1)
    sim.set_param("sm.slope", -5.0)
    sim.reset()
    res = sim.run(steps=300)
    assert sim._loop is loop
    first = np.flatnonzero(res["sm.mode"].ravel() == 1)[0]
    assert first == 192  # (k - 100)/900 > 0.1 first at k = 191
    y = res["sm.y"].ravel()
    f_latched = (191 - 100) / 900
    np.testing.assert_allclose(y[192:220], f_latched - 5.0 * np.arange(28) * DT, atol=1e-12)


def test_first_declared_transition_wins_and_boolean_combinations():
    m = Machine(modes=("a", "b", "c", "d"), inputs={"u": 2}, outputs={"y": 1}, terminal=("b", "c", "d"))
    u = m.input("u")
    m.transition("a", "b", when=(u[0] > 1.0) & (u[1] > 1.0), name="both")
    m.transition("a", "c", when=(u[0] > 1.0) | (u[1] < -1.0))
    m.transition("a", "d", when=~((u[1] <= 5.0) & (m.time < 10.0)))  # u1 > 5 or t >= 10
    cases = [
        ([2.0, 2.0], "b"),   # both b and c hold: b is declared first
        ([2.0, 0.0], "c"),
        ([0.0, -2.0], "c"),
        ([0.0, 6.0], "d"),
    ]
    for value, expected in cases:
        data = np.zeros((20, 2))
        data[10] = value
        sm, sim, res = run_machine(m, data)
        assert res.stopped_by == "sm" and len(res) == 11, value
        assert sm.modes[int(sim.get_state("sm")["mode"])] == expected, value


def test_norm_guard_and_stop_again_on_a_further_run():
    m = Machine(modes=("run", "fault"), inputs={"f": 3}, outputs={"f_out": 3}, params={"f_max": 5.0},
                terminal=("fault",), registers={"f_at_fault": 3})
    f = m.input("f")
    m.transition("*", "fault", when=f.norm() > m.param("f_max"), latch={"f_at_fault": f})
    m.output("run", f_out=f)
    data = np.zeros((100, 3))
    data[:, 0] = 3.0
    data[40:, 1] = 3.9   # |f| = 4.92: below 5
    data[60:, 1] = 4.1   # |f| = 5.07: above
    sm, sim, res = run_machine(m, data)
    assert res.stopped_by == "sm" and len(res) == 61
    np.testing.assert_allclose(sm.registers_of(sim.get_state("sm"))["f_at_fault"], [3.0, 4.1, 0.0])
    np.testing.assert_allclose(res["sm.f_out"][:60], data[:60])  # direct feedthrough in mode run
    again = sim.run(steps=10)
    assert again.stopped_by == "sm" and len(again) == 1


def test_waveforms_start_at_mode_entry_on_a_multirate_diagram():
    # the machine runs at 1 kHz on a 5 kHz base tick; the waveform is sin(2 pi f t_mode)
    m = Machine(modes=("idle", "excite"), inputs={"go": 1}, outputs={"p": 2}, params={"A": 0.5},
                frequencies=(3.0,))
    go = m.input("go")
    m.transition("idle", "excite", when=go > 0.5)
    w = m.omega(0)
    A = m.param("A")
    from palpate.blocks.supervisory import concat
    m.output("excite", p=concat(A * m.sin(0), A * w * m.cos(0)))
    data = np.zeros(5000)
    data[1003:] = 1.0  # first seen by the 1 kHz machine at base tick 1005
    _, sim, res = run_machine(m, data, dt=2e-4, sm_kw=dict(sample_time=1e-3))
    k = np.arange(len(res))
    mode = res["sm.mode"].ravel()
    entry = 1010  # guard true in the update of base tick 1005; effective 5 base ticks later
    assert np.all(mode[k < entry] == 0) and np.all(mode[k >= entry] == 1)
    np.testing.assert_allclose(sim.get_state("sm")["entry_times"][1], entry * 2e-4)
    due = k[(k >= entry) & (k % 5 == 0)]
    t = (due - entry) * 2e-4
    p = res["sm.p"][due]
    np.testing.assert_allclose(p[:, 0], 0.5 * np.sin(2 * np.pi * 3.0 * t), atol=1e-12)
    np.testing.assert_allclose(p[:, 1], 0.5 * 2 * np.pi * 3.0 * np.cos(2 * np.pi * 3.0 * t), atol=1e-12)
    # held between the machine's ticks
    np.testing.assert_array_equal(res["sm.p"][entry + 1:entry + 5], np.repeat(res["sm.p"][entry:entry + 1], 4, 0))


def test_feedthrough_is_exact():
    m = Machine(modes=("a",), inputs={"guard_only": 1, "shown": 2}, outputs={"y": 2})
    m.transition("a", "a", when=m.input("guard_only") > 0.0)
    m.output("a", y=m.input("shown") * 2.0)
    sm = StateMachine(m)
    assert sm.has_feedthrough("shown", "y")
    assert not sm.has_feedthrough("guard_only", "y")
    assert not sm.has_feedthrough("shown", "mode")


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda m: m.transition("nowhere", "b"), "unknown mode 'nowhere'"),
        (lambda m: m.output("a", y=m.input("u")), "width 2 for an output of width 1"),
        (lambda m: m.output("a", z=1.0), "unknown output 'z'"),
        (lambda m: m.input("u")[0] * m.input("u")[1], "product of two signals is not affine"),
        (lambda m: m.transition("a", "b", latch={"nope": 1.0}), "unknown register 'nope'"),
        (lambda m: bool(m.input("u")[0] > 1.0), "no truth value"),
        (lambda m: m.param("missing"), "unknown parameter 'missing'"),
        (lambda m: m.sin(3), "frequency index 3 out of range"),
        (lambda m: m.input("u") / m.input("u"), "division by a signal"),
    ],
)
def test_bad_descriptions_raise_clear_errors(build, match):
    m = Machine(modes=("a", "b"), inputs={"u": 2}, outputs={"y": 1}, registers={"r": 1}, params={"g": 1.0},
                frequencies=(1.0,))
    with pytest.raises((ValueError, TypeError), match=match):
        build(m)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(modes=()), "at least one mode"),
        (dict(modes=("a", "a")), "duplicate"),
        (dict(modes=("a",), initial="b"), "initial: unknown mode 'b'"),
        (dict(modes=("a",), outputs={"mode": 1}), "built-in output"),
        (dict(modes=("a",), inputs={"x": 0}), "width of 'x' must be a positive integer"),
        (dict(modes=("a",), params={"frequencies": 1.0}), "reserved"),
        (dict(modes=("a",), terminal=("z",)), "terminal: unknown mode"),
    ],
)
def test_bad_machines_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Machine(**kwargs)


def test_a_coefficient_dividing_by_a_zero_parameter_is_a_named_error_at_construction_and_at_set_param():
    """Issue 24 item 8: was ZeroDivisionError from the coefficient's evaluation."""
    m = Machine(modes=("a", "b"), inputs={"f": 1}, outputs={"y": 1}, params={"d": 0.0, "g": 2.0})
    m.transition("a", "b", when=m.input("f") / m.param("d") > 1.0)
    with pytest.raises(ValueError, match=r"StateMachine coefficient \(1\.0 / d\[0\]\) divides by zero with the "
                                         r"parameters \{'d': \[0\.0\]\}"):
        StateMachine(m, sample_time=1e-3)
    ok = Machine(modes=("a", "b"), inputs={"f": 1}, outputs={"y": 1}, params={"g": 2.0})
    ok.output("a", y=ok.input("f") / ok.param("g"))
    block = StateMachine(ok, sample_time=1e-3)
    with pytest.raises(ValueError, match=r"divides by zero with the parameters \{'g': \[0\.0\]\}"):
        block.pack_params({**block.params, "g": 0.0}, 1e-3)
    with pytest.raises(ValueError, match=r"a StateMachine expression divides 1\.0 by zero"):
        ok.output("b", y=ok.input("f") / 0.0)
