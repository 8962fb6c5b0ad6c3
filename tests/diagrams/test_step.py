"""sim.step(name=value): every numeric input type takes the fast path and gives the trajectory of the validated one.

Issue 27 item 1 (every input type) and issue 24 item 5 (a failed step applies no
input; ``set_input`` and ``get_param`` agree). The reference is the closed-form
recursion of the gain and low-pass pair.
"""

import numpy as np
import pytest

from palpate.blocks import FirstOrderLowPass, Gain
from palpate.diagrams import Diagram, DiagramError


def _sim(width):
    d = Diagram(dt=0.01)
    d.add("g", Gain(2.0))
    d.add("lp", FirstOrderLowPass(5.0))
    d.export_input("ref", "g.u", width=width)
    d.connect("g.y", "lp.u")
    d.export_output("y", "lp.y")
    d.export_output("doubled", "g.y")
    return d.compile()


def _expected(inputs, dt=0.01, cutoff=5.0):
    alpha = 1.0 - np.exp(-2 * np.pi * cutoff * dt)
    y, out = np.zeros_like(np.atleast_1d(inputs[0]), dtype=float), []
    for u in inputs:
        y = y + alpha * (2.0 * np.asarray(u, dtype=float) - y)
        out.append(y.copy())
    return np.array(out)


@pytest.mark.parametrize("kind", ["float", "int", "list"])
def test_step_with_scalars_matches_the_recursion(kind):
    sim = _sim(1)
    values = [0.5, 1.0, -2.0, 3.0, 0.0]
    cast = {"float": float, "int": lambda v: int(v) if float(v).is_integer() else v, "list": lambda v: [v]}[kind]
    got = [sim.step(ref=cast(v))["y"] for v in values]
    np.testing.assert_allclose(np.array(got)[:, 0], _expected(values)[:, 0], rtol=1e-14)
    np.testing.assert_array_equal(sim.get_param("ref.value"), [0.0])


def test_step_with_vectors_and_the_outputs_are_copies():
    sim = _sim(3)
    inputs = [np.array([1.0, 2.0, 3.0]), np.array([0.0, -1.0, 4.0])]
    first = sim.step(ref=inputs[0])
    first["doubled"][:] = 99.0
    second = sim.step(ref=inputs[1])
    np.testing.assert_allclose(second["y"], _expected(inputs)[1], rtol=1e-14)
    np.testing.assert_array_equal(second["doubled"], 2.0 * inputs[1])
    np.testing.assert_array_equal(sim.get_param("ref.value"), inputs[1])


@pytest.mark.parametrize("bad, match", [
    (float("nan"), "NaN"),
    (np.array([np.nan, 0.0, 0.0]), "NaN"),
    (np.array([1.0, 2.0]), r"input 'ref' has width 3; got 2 values: \[1.0, 2.0\]"),
    ([1.0, 2.0, 3.0, 4.0], r"input 'ref' has width 3; got 4 values"),
    ("1.0", r"input 'ref'"),
    (np.array([1, 2, 3], dtype=np.int64), None),
])
def test_step_validates_what_the_fast_path_does_not_take(bad, match):
    sim = _sim(3) if np.ndim(bad) else _sim(1)
    if match is None:
        sim.step(ref=bad)
        np.testing.assert_array_equal(sim.get_param("ref.value"), [1.0, 2.0, 3.0])
        return
    with pytest.raises(ValueError, match=match):
        sim.step(ref=bad)
    assert sim.k == 0


def test_step_names_an_unknown_input():
    sim = _sim(1)
    with pytest.raises(DiagramError, match=r"unknown external input 'reff'; inputs: \['ref'\]"):
        sim.step(reff=1.0)


SCALARS = [0.5, 1.0, -2.0, 3.0, 0.25]

ONE_WIDE = {
    "float": float, "int": lambda v: int(v) if float(v).is_integer() else v,
    "np.float64": np.float64, "np.float32": np.float32, "np.float16": np.float16,
    "np.int8": lambda v: np.int8(v) if float(v).is_integer() else np.float64(v),
    "np.int64": lambda v: np.int64(v) if float(v).is_integer() else np.float64(v),
    "np.uint16": lambda v: np.uint16(v) if float(v).is_integer() and v >= 0 else np.float64(v),
    "0-d array": lambda v: np.array(v), "0-d float32 array": lambda v: np.array(v, dtype=np.float32),
    "1-d array": lambda v: np.array([v]), "1-d int array": lambda v: np.array([int(v)]) if float(v).is_integer()
    else np.array([v]), "list": lambda v: [v], "tuple": lambda v: (v,), "list of np.float32": lambda v: [np.float32(v)],
}


@pytest.fixture(scope="module")
def one_wide():
    return _sim(1)


@pytest.mark.parametrize("kind", sorted(ONE_WIDE))
def test_every_input_type_gives_the_trajectory_of_the_validated_path(one_wide, kind):
    sim = one_wide
    sim.reset()
    cast = ONE_WIDE[kind]
    inputs = [cast(v) for v in SCALARS]
    as_floats = [float(np.asarray(v, dtype=np.float64).reshape(-1)[0]) for v in inputs]
    got = np.array([sim.step(ref=v)["y"] for v in inputs])[:, 0]
    np.testing.assert_allclose(got, _expected(as_floats)[:, 0], rtol=1e-14)
    np.testing.assert_array_equal(sim.get_param("ref.value"), [as_floats[-1]])
    sim.reset()
    slow = []
    for v in as_floats:
        sim.set_param("ref.value", np.array([v]))  # the validated path
        slow.append(sim.step()["y"][0])
    np.testing.assert_array_equal(got, slow)


THREE_WIDE = {
    "float64 array": lambda v: np.array(v), "float32 array": lambda v: np.array(v, dtype=np.float32),
    "int array": lambda v: np.array(v).astype(np.int32), "list": list, "tuple": tuple,
    "list of numpy numbers": lambda v: [np.float64(e) for e in v],
}


@pytest.fixture(scope="module")
def three_wide():
    return _sim(3)


@pytest.mark.parametrize("kind", sorted(THREE_WIDE))
def test_every_vector_type_gives_the_trajectory_of_the_validated_path(three_wide, kind):
    sim = three_wide
    sim.reset()
    vectors = [[1.0, 2.0, 3.0], [0.0, -1.0, 4.0], [5.0, 5.0, -5.0]]
    inputs = [THREE_WIDE[kind](v) for v in vectors]
    as_floats = [np.asarray(v, dtype=np.float64) for v in inputs]
    got = np.array([sim.step(ref=v)["y"] for v in inputs])
    np.testing.assert_allclose(got, _expected(as_floats), rtol=1e-14)
    np.testing.assert_array_equal(sim.get_param("ref.value"), as_floats[-1])


def test_a_scalar_fills_a_wide_input(three_wide):
    sim = three_wide
    sim.reset()
    for value in (2.0, np.float32(2.0), np.int64(2), np.array(2.0)):
        np.testing.assert_array_equal(sim.step(ref=value)["doubled"], [4.0, 4.0, 4.0])


def _two_inputs():
    d = Diagram(dt=0.01)
    d.add("gu", Gain(2.0))
    d.add("gv", Gain(3.0))
    d.export_input("u", "gu.u", width=1)
    d.export_input("v", "gv.u", width=2)
    d.export_output("yu", "gu.y")
    d.export_output("yv", "gv.y")
    return d.compile()


@pytest.mark.parametrize("bad", [np.array([1.0, 2.0, 3.0]), [np.nan, 1.0], "x", None])
def test_a_failed_step_applies_no_input_and_runs_no_tick(bad):
    sim = _two_inputs()
    sim.step(u=1.0, v=[1.0, 1.0])
    with pytest.raises(ValueError, match="input 'v'"):
        sim.step(u=5.0, v=bad)
    assert sim.k == 1
    np.testing.assert_array_equal(sim.get_param("u.value"), [1.0])
    np.testing.assert_array_equal(sim.get_param("v.value"), [1.0, 1.0])
    out = sim.step()
    np.testing.assert_array_equal(out["yu"], [2.0])
    np.testing.assert_array_equal(out["yv"], [3.0, 3.0])


def test_an_input_set_twice_reads_back_what_the_run_uses():
    sim = _two_inputs()
    for first, second in ([[1.0], 2.0], [7.0, np.array([3.0])], [np.float32(4.0), (5.0,)]):
        sim.set_input("u", first)
        sim.set_input("u", second)
        value = float(np.asarray(second, dtype=float).reshape(-1)[0])
        np.testing.assert_array_equal(sim.get_param("u.value"), [value])
        np.testing.assert_array_equal(sim.step()["yu"], [2.0 * value])
    sim.step(u=9.0)
    np.testing.assert_array_equal(sim.get_param("u"), {"value": np.array([9.0])})
