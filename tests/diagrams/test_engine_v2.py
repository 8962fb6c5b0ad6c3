"""Engine v2 (issue 17): literal sizes in the table loop, stack working copies in the specialized loop,
the set_param fast path. Each is checked against the path it replaces."""

import math

import numpy as np
import pytest

from palpate.blocks import PID, Constant, DiscreteStateSpace, FirstOrderLowPass, MovingAverage, Sine
from palpate.diagrams import Diagram, DiagramError, SimulationError
from palpate.diagrams.compiler import DISPATCH, LITERAL_MAX, MAX_VARIANTS, build_layout, sizes_read

from ..loops import feedback_loop
from .test_runtime import FailAtTick7, TickCounter


def _pid_loop():
    return feedback_loop(Diagram(dt=1e-3), ("ref", Sine(amplitude=1.0, frequency=2.0)), {
        "pid": PID(kp=3.0, ki=20.0, kd=0.05, derivative_filter=100.0, lower=-5.0, upper=5.0),
        "plant": DiscreteStateSpace([[1.0, 1e-3], [-0.1, 0.99]], [[0.0], [1e-3]], [[1.0, 0.0]]),
        "ma": MovingAverage(5),
    })


def test_variants_give_the_small_sizes_a_kernel_reads_literals_and_cap_the_branches_per_kind():
    d = Diagram(dt=0.01)
    d.add("src", Sine())
    d.add("big", Constant(np.zeros(LITERAL_MAX + 1)))
    for i in range(MAX_VARIANTS + 2):
        d.add(f"c{i}", Constant(np.ones(i + 1)))
    prev = "src.y"
    for i in range(3):
        d.add(f"lp{i}", FirstOrderLowPass(cutoff=5.0))
        d.connect(prev, f"lp{i}.u")
        prev = f"lp{i}.y"
    lay = build_layout(d)

    def variant(name):
        return lay.variants[int(lay.sched[lay.blocks.index(lay.by_name[name]), DISPATCH])]

    read = sizes_read(FirstOrderLowPass.output) | sizes_read(FirstOrderLowPass.update)
    assert "y" in read and "p" not in read            # the coefficients are indexed, never sized
    lp = variant("lp0")
    assert (lp.nx, lp.nu, lp.npar, lp.ny) == tuple(1 if a in read else None for a in "xupy")
    assert variant("big").ny is None                   # above LITERAL_MAX: data
    const = {variant(f"c{i}") for i in range(MAX_VARIANTS + 2)} | {variant("big")}
    assert len(const) <= MAX_VARIANTS + 1
    for i in range(MAX_VARIANTS + 2):
        assert variant(f"c{i}").ny in (i + 1, None)


def test_a_kernel_too_large_to_inline_reads_no_literal_size():
    from palpate.diagrams import compiler

    assert sizes_read(DiscreteStateSpace.output) == {"x", "u", "y"}
    assert compiler.INLINE_MAX < 10_000
    try:
        compiler.INLINE_MAX, saved = 0, compiler.INLINE_MAX
        assert sizes_read(DiscreteStateSpace.output) == set()
    finally:
        compiler.INLINE_MAX = saved


def test_table_loop_with_literal_sizes_equals_the_loop_with_sizes_as_data():
    from palpate.diagrams.codegen import load_loop

    sim = _pid_loop().compile(log=None)
    generic = load_loop(sim.layout.kinds, None, False, None)
    assert generic is not sim._loop
    lay = sim.layout
    X, S, U = lay.x0.copy(), np.zeros(lay.n_signals), np.zeros(lay.n_gather_scratch)
    status = np.array([0, 0, -1, 0], dtype=np.int64)
    generic(0, 500, lay.sched, lay.late, X, sim.P, S, U, lay.gather_index, sim._no_log, sim._no_rows, 1, status)
    sim.run(steps=500)
    np.testing.assert_array_equal(sim.X, X)
    np.testing.assert_array_equal(sim.S, S)


def test_specialized_loop_with_stack_copies_equals_the_table_loop_across_calls_and_steps():
    table = _pid_loop().compile(log=["plant.y", "pid.y"])
    special = _pid_loop().compile(log=["plant.y", "pid.y"], specialize=True)
    assert special._stacked
    a = table.run(steps=300)
    b1 = special.run(steps=120)
    for _ in range(5):
        special.step()
    b2 = special.run(steps=175)
    for name in ("plant.y", "pid.y"):
        np.testing.assert_array_equal(np.concatenate([b1[name], b2[name]]), np.concatenate([a[name][:120], a[name][125:]]))
    np.testing.assert_array_equal(special.X, table.X)
    np.testing.assert_array_equal(special.S, table.S)
    special.set_state("pid.i", [0.25])
    table.set_state("pid.i", [0.25])
    special.run(steps=10)
    table.run(steps=10)
    np.testing.assert_array_equal(special.X, table.X)


def test_a_kernel_raising_in_the_stack_copies_fails_as_the_table_loop_does():
    def build():
        d = Diagram(dt=0.01)
        d.add("clock", TickCounter())
        d.add("fail", FailAtTick7())
        d.connect("clock.y", "fail.u")
        return d

    results = []
    for specialize in (False, True):
        sim = build().compile(specialize=specialize)
        assert sim._stacked == specialize
        with pytest.raises(SimulationError, match="deliberate failure") as err:
            sim.run(steps=100)
        results.append((err.value.result, sim.X.copy(), sim.S.copy(), sim.k))
    (ra, xa, sa, ka), (rb, xb, sb, kb) = results
    assert len(ra) == len(rb) == 7 and ka == kb
    np.testing.assert_array_equal(ra["clock.y"], rb["clock.y"])
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(sa, sb)


def test_pid_pack_equals_the_numpy_coefficients_and_stores_the_reciprocal():
    pid = PID(kp=[1.0, 2.0], ki=[0.5, 0.0], kd=[0.1, 0.3], derivative_filter=[50.0, math.inf], lower=-1.0, upper=2.0)
    d = Diagram(dt=0.002)
    d.add("c", Constant([0.1, -0.2]))
    d.add("pid", pid)
    d.connect("c.y", "pid.u")
    sim = d.compile(log=None)
    block = sim.block("pid")
    kp, kit, kdnf, a, den, lo, hi = block._coefficients(block.params, 0.002)
    expected = np.concatenate([kp, kit, kdnf, a, 1.0 / den, lo, hi])
    np.testing.assert_array_equal(block.pack_params(block.params, 0.002), expected)
    np.testing.assert_array_equal(sim.P[sim.layout.by_name["pid"].p], expected)


def _slow_set(sim, name, value):
    """set_param through the full validation only (the fast path bypassed)."""
    slots = sim._param_slots
    sim._param_slots = {}
    try:
        sim.set_param(name, value)
    finally:
        sim._param_slots = slots


@pytest.mark.parametrize("name, value", [
    ("pid.kp", 150.0), ("pid.kp", 7), ("pid.ki", np.array(3.5)), ("pid.lower", -math.inf),
    ("pid.derivative_filter", math.inf), ("plant.A", np.array([[1.0, 2e-3], [-0.2, 0.98]])),
    ("ref.amplitude", 0.5),
])
def test_set_param_fast_path_gives_what_the_full_path_gives(name, value):
    fast, slow = _pid_loop().compile(log=None), _pid_loop().compile(log=None)
    fast.set_param(name, value)
    _slow_set(slow, name, value)
    np.testing.assert_array_equal(fast.P, slow.P)
    np.testing.assert_array_equal(fast.get_param(name), slow.get_param(name))
    fast.run(steps=50)
    slow.run(steps=50)
    np.testing.assert_array_equal(fast.X, slow.X)


def test_set_param_fast_path_copies_the_array_it_is_given():
    sim = _pid_loop().compile(log=None)
    A = np.array([[1.0, 2e-3], [-0.2, 0.98]])
    sim.set_param("plant.A", A)
    A[0, 0] = 5.0
    assert sim.get_param("plant.A")[0, 0] == 1.0


@pytest.mark.parametrize("name, value, match", [
    ("pid.kp", math.nan, "contains NaN"),
    ("pid.kp", np.array(math.nan), "contains NaN"),
    ("plant.A", np.array([[1.0, math.nan], [0.0, 1.0]]), "contains NaN"),
    ("pid.kp", math.inf, "PID kp must be finite"),
    ("ref.amplitude", math.inf, "must be finite"),
    ("plant.A", np.zeros((3, 3)), r"must have shape \(2, 2\)"),
    ("pid.kp", np.array([1.0, 2.0]), r"must have shape \(\)"),
    ("pid.lower", 10.0, "lower must not exceed upper"),
    ("pid.derivative_filter", -1.0, "derivative_filter must be positive"),
])
def test_set_param_fast_path_still_refuses_what_the_full_path_refuses(name, value, match):
    sim = _pid_loop().compile(log=None)
    before = sim.P.copy()
    with pytest.raises((DiagramError, ValueError), match=match):
        sim.set_param(name, value)
    np.testing.assert_array_equal(sim.P, before)


@pytest.mark.parametrize("specialize", [False, True])
def test_called_kernels_compute_what_inlined_kernels_compute(monkeypatch, specialize):
    from palpate.diagrams import compiler

    inlined = _pid_loop().compile(log=["plant.y", "pid.y"], specialize=specialize)
    monkeypatch.setattr(compiler, "INLINE_MAX", 0)
    called = _pid_loop().compile(log=["plant.y", "pid.y"], specialize=specialize)
    assert called._loop is not inlined._loop
    a, b = inlined.run(steps=400), called.run(steps=400)
    for name in ("plant.y", "pid.y"):
        np.testing.assert_array_equal(a[name], b[name])
    np.testing.assert_array_equal(inlined.X, called.X)


def test_a_called_kernel_that_raises_fails_the_run_with_its_message(monkeypatch):
    from palpate.diagrams import compiler

    monkeypatch.setattr(compiler, "INLINE_MAX", 0)
    d = Diagram(dt=0.01)
    d.add("clock", TickCounter())
    d.add("fail", FailAtTick7())
    d.connect("clock.y", "fail.u")
    with pytest.raises(SimulationError, match="deliberate failure") as err:
        d.compile().run(steps=100)
    assert len(err.value.result) == 7


def test_a_process_generates_few_new_sized_loops_per_set_of_kinds_then_shares_the_generic_one(monkeypatch, tmp_path):
    from palpate.diagrams import codegen

    monkeypatch.setenv("PALPATE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(codegen, "_loaded", {})
    monkeypatch.setattr(codegen, "_new_sized_loops", {})
    monkeypatch.setattr(codegen, "SIZED_LOOPS_PER_KINDS", 1)

    def diagram(width):
        d = Diagram(dt=0.01)
        d.add("src", Sine(amplitude=np.arange(1.0, width + 1.0), frequency=1.0))
        d.add("lp", FirstOrderLowPass(cutoff=3.0))
        d.connect("src.y", "lp.u")
        return d

    widths = (7, 8, 9)
    sims = [diagram(w).compile(log=["lp.y"]) for w in widths]
    loops = {id(s._loop) for s in sims}
    assert len(loops) <= 2                        # at most one new sized loop, then the generic one
    for w, sim in zip(widths, sims):
        reference = diagram(w).compile(log=["lp.y"], specialize=True).run(steps=50)["lp.y"]
        np.testing.assert_array_equal(sim.run(steps=50)["lp.y"], reference)


def test_a_diagram_above_one_segment_is_specialized_without_a_warning():
    """More than SEGMENT_BLOCKS blocks: specialize=True specializes (in segments), no warning, same numbers.

    It used to warn and run the table loop above 48 blocks (issue 28).
    """
    import warnings

    from palpate.diagrams.codegen import SEGMENT_BLOCKS

    d = Diagram(dt=1e-3)
    d.add("src", Sine(amplitude=1.0, frequency=2.0))
    prev = "src.y"
    for i in range(SEGMENT_BLOCKS):
        d.add(f"lp{i}", FirstOrderLowPass(0.02))
        d.connect(prev, f"lp{i}.u")
        prev = f"lp{i}.y"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sim = d.compile(log=[prev], specialize=True, progress=False)
    assert sim.specialized and sim._stacked
    assert "outputs_1" in sim._loop.py_func.__globals__   # the second segment's function
    ref = d.compile(log=[prev], progress=False).run(steps=200)[prev]
    np.testing.assert_array_equal(sim.run(steps=200)[prev], ref)
