"""Function: y = fn(u) through numba, one or several input ports, with and without feedthrough."""

import numpy as np
import pytest

from palpate.blocks import Function
from palpate.blocks.testing import run_block


def polar(u):
    return np.hypot(u[0], u[1]), np.arctan2(u[1], u[0])


def weighted(a, b):
    return (a[0] * b[0] + a[1] * b[1] + b[2],)


def test_a_function_of_one_port_equals_the_python_function():
    u = np.random.default_rng(0).normal(size=(200, 2))
    y = run_block(Function(polar, inputs=2, outputs=2), {"u": u}).outputs["y"]
    np.testing.assert_allclose(y, np.column_stack([np.hypot(u[:, 0], u[:, 1]), np.arctan2(u[:, 1], u[:, 0])]),
                               rtol=1e-15)


def test_several_ports_each_get_their_array_and_feedthrough_false_delays_one_sample():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(50, 2)), rng.normal(size=(50, 3))
    expected = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + b[:, 2]
    block = Function(weighted, inputs=[2, 3])
    assert list(block.inputs) == ["u1", "u2"]
    np.testing.assert_allclose(run_block(block, {"u1": a, "u2": b}).outputs["y"][:, 0], expected, rtol=1e-14)
    held = Function(weighted, inputs=[2, 3], feedthrough=False)
    assert not held.has_feedthrough("u1", "y")
    y = run_block(held, {"u1": a, "u2": b}).outputs["y"][:, 0]
    np.testing.assert_allclose(y, np.concatenate([[0.0], expected[:-1]]), rtol=1e-14)


def wrong_width(u):
    return (u[0], u[0], u[0])


class _Config:
    gain = 2.0


CONFIG = _Config()


def not_numba(u):
    return (CONFIG.gain * u[0],)


def returns_a_matrix(u):
    return ((u[0], u[0]),)


@pytest.mark.parametrize("make, match", [
    (lambda: Function(wrong_width, inputs=1, outputs=2), "Function 'wrong_width' fn returned 3 values, but outputs=2"),
    (lambda: Function(not_numba), r"Function 'not_numba' fn: calling not_numba\(zeros\(1\)\) failed: TypingError"),
    (lambda: Function(returns_a_matrix, outputs=2), r"Function 'returns_a_matrix' fn returned \(1, 2\) values"),
    (lambda: Function(42), "Function fn must be callable"),
    (lambda: Function(polar, inputs=0), "Function 'polar' inputs must be an integer >= 1"),
    (lambda: Function(polar, inputs=[1] * 9), "Function 'polar' inputs must be a width or a list of 1 to 8"),
    (lambda: Function(polar, inputs=2, outputs=2, feedthrough="yes"), "feedthrough must be True or False"),
])
def test_bad_functions_are_refused_naming_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()
