"""The one set of argument checks (blocks/checks.py): what each accepts, and its one message style."""

from __future__ import annotations

import math

import numpy as np
import pytest

from palpate.blocks import checks


def _message(fn, *args, **kwargs) -> str:
    with pytest.raises(ValueError) as info:
        fn(*args, **kwargs)
    return str(info.value)


SCALARS = [3, 3.0, np.float64(3.0), np.float32(3.0), np.int64(3), np.array(3.0), np.array([3.0])]


@pytest.mark.parametrize("value", SCALARS, ids=lambda v: type(v).__name__ + str(np.shape(v)))
def test_scalar_checks_take_python_and_numpy_scalars(value):
    for check in (checks.real, checks.finite, checks.positive, checks.non_negative):
        out = check("f", value)
        assert type(out) is float and out == 3.0
    assert checks.in_range("f", value, 0, 3) == 3.0


@pytest.mark.parametrize("value", [None, True, np.bool_(False), "3", [1.0, 2.0], np.zeros(2), object()])
def test_scalar_checks_refuse_what_is_not_one_number(value):
    message = _message(checks.positive, "PID kp", value)
    assert message.startswith("PID kp must be a positive finite number, got ")


def test_none_is_reported_as_none_never_as_nan():
    for fn, args in [(checks.positive, ()), (checks.float_array, ()), (checks.finite_array, ((3,),)),
                     (checks.per_axis, ()), (checks.vector3, ()), (checks.symmetric_positive_definite, (3,)),
                     (checks.count, ()), (checks.finite_or_inf, ())]:
        message = _message(fn, "step_min", None, *args)
        assert message.startswith("step_min must be ") and message.endswith("got None"), message
        assert "NaN" not in message


@pytest.mark.parametrize("value, ok", [(1e-300, True), (0.0, False), (-1.0, False), (math.inf, False),
                                       (math.nan, False)])
def test_positive(value, ok):
    if ok:
        assert checks.positive("x", value) == value
    else:
        assert _message(checks.positive, "x", value) == f"x must be a positive finite number, got {value!r}"
    assert checks.positive("x", math.inf, allow_inf=True) == math.inf


def test_non_negative_accepts_zero():
    assert checks.non_negative("x", 0.0) == 0.0
    assert _message(checks.non_negative, "x", -0.5) == "x must be a non-negative finite number, got -0.5"


@pytest.mark.parametrize("value, lo_open, hi_open, ok", [
    (0.0, False, False, True), (0.0, True, False, False), (1.0, False, True, False), (1.0, True, False, True),
    (0.5, True, True, True), (1.5, False, False, False), (math.nan, False, False, False),
])
def test_in_range_open_and_closed_ends(value, lo_open, hi_open, ok):
    if ok:
        assert checks.in_range("lam", value, 0.0, 1.0, lo_open=lo_open, hi_open=hi_open) == value
    else:
        message = _message(checks.in_range, "lam", value, 0.0, 1.0, lo_open=lo_open, hi_open=hi_open)
        interval = f"{'(' if lo_open else '['}0, 1{')' if hi_open else ']'}"
        assert message == f"lam must be a finite number in {interval}, got {value!r}"


def test_integers_refuse_bool_and_floats_and_accept_numpy_ints():
    assert checks.count("n", np.int32(4)) == 4 and type(checks.count("n", np.int64(4))) is int
    assert checks.count("n", np.array(4)) == 4
    assert checks.count("n", 0, minimum=0) == 0
    assert _message(checks.count, "n", True) == "n must be an integer >= 1, got True"
    assert _message(checks.count, "n", 2.0) == "n must be an integer >= 1, got 2.0"
    assert _message(checks.count, "n", 0) == "n must be an integer >= 1, got 0"
    assert _message(checks.integer, "k", 11, 0, 10) == "k must be an integer from 0 to 10, got 11"
    assert _message(checks.count, "inputs", -1, 0) == "inputs must be an integer >= 0, got -1"
    assert _message(checks.count, "taps", 1, 2) == "taps must be an integer >= 2, got 1"


def test_float_arrays_name_nan_infinities_and_shape():
    np.testing.assert_array_equal(checks.finite_or_inf("lim", [1.0, math.inf]), [1.0, math.inf])
    assert _message(checks.finite_or_inf, "lim", [1.0, math.nan]) == (
        "lim must be numbers without NaN, got [1.0, nan] (contains NaN at index (1,))")
    assert _message(checks.finite_array, "A", [[0.0, math.inf]]) == (
        "A must be finite, got [[0.0, inf]] (an infinity at index (0, 1))")
    assert _message(checks.finite_array, "A", np.zeros(3), (2,)).startswith("A must have shape (2,), got ")
    np.testing.assert_array_equal(checks.finite_array("A", 2.0, (2, 2), broadcast=True), np.full((2, 2), 2.0))
    assert _message(checks.float_array, "M", "heavy") == "M must be numeric, got 'heavy'"
    big = np.zeros(100)
    big[37] = math.nan
    assert _message(checks.finite_array, "data", big) == (
        "data must be numbers without NaN, got an array of shape (100,) (contains NaN at index (37,))")


def test_a_float_array_is_a_copy():
    source = np.ones(3)
    out = checks.finite_array("v", source)
    out[0] = 5.0
    assert source[0] == 1.0


def test_per_axis_takes_a_scalar_or_three_values():
    np.testing.assert_array_equal(checks.per_axis("robot mass", 2.0), [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(checks.per_axis("robot mass", np.array([1, 2, 3])), [1.0, 2.0, 3.0])
    assert _message(checks.per_axis, "robot mass", [1.0, 2.0]) == (
        "robot mass must be a scalar or 3 finite numbers, got [1.0, 2.0]")
    assert _message(checks.per_axis, "robot mass", [1.0, 0.0, 2.0], minimum=0) == (
        "robot mass must be a scalar or 3 finite numbers > 0, got [1.0, 0.0, 2.0]")
    np.testing.assert_array_equal(checks.per_axis("limit", math.inf, minimum=0, allow_inf=True), [math.inf] * 3)


def test_vector3_and_unit_directions():
    np.testing.assert_allclose(checks.vector3("normal", [0, 0, 2], unit=True), [0, 0, 1])
    assert _message(checks.vector3, "normal", [0, 0, 0], unit=True) == (
        "normal must be 3 finite numbers (a nonzero direction), got [0, 0, 0]")
    assert _message(checks.vector3, "start", [1, 2]) == "start must be 3 finite numbers, got [1, 2]"


def test_symmetric_positive_definite_against_eigenvalues():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    spd = a @ a.T + 0.1 * np.eye(4)
    np.testing.assert_array_equal(checks.symmetric_positive_definite("P", spd, 4), spd)
    np.testing.assert_array_equal(checks.symmetric_positive_definite("P", 2.0, 3), 2.0 * np.eye(3))
    np.testing.assert_array_equal(checks.symmetric_positive_definite("P", [1.0, 2.0], 2), np.diag([1.0, 2.0]))
    singular = np.outer([1.0, 2.0], [1.0, 2.0])
    assert np.linalg.eigvalsh(singular).min() < 1e-12
    assert "smallest eigenvalue" in _message(checks.symmetric_positive_definite, "P", singular, 2)
    np.testing.assert_array_equal(checks.symmetric_positive_semidefinite("K", singular, 2), singular)
    assert "(not symmetric)" in _message(checks.symmetric_positive_definite, "P", [[1.0, 0.5], [0.0, 1.0]])
    assert _message(checks.symmetric_positive_definite, "P", np.eye(3), 2).startswith(
        "P must be a scalar, its diagonal (2,) or a (2, 2) symmetric positive definite matrix, got ")


def test_one_of_identifier_callable_width():
    assert checks.one_of("method", "zoh", ("zoh", "tustin")) == "zoh"
    assert _message(checks.one_of, "method", "euler", ("zoh", "tustin")) == (
        "method must be one of 'zoh', 'tustin', got 'euler'")
    assert checks.identifier("name", "pid_1") == "pid_1"
    assert _message(checks.identifier, "state name", "a b") == (
        "state name must be an identifier-like string (letters, digits, _), got 'a b'")
    assert checks.callable_("rhs", len) is len
    assert _message(checks.callable_, "ODE rhs", 3) == "ODE rhs must be callable (a function), got 3"
    assert checks.width("width", None) is None and checks.width("width", np.int64(3)) == 3
    assert _message(checks.width, "width", -3) == (
        f"width must be an integer from 0 to {checks.MAX_WIDTH} or None (inherit), got -3")
    assert _message(checks.width, "width", True).endswith("got True")


def test_limits_broadcasts_and_names_the_offending_channel():
    lo, hi = checks.limits("Clip", -1.0, np.array([1.0, np.inf]), 2)
    np.testing.assert_array_equal(lo, [-1.0, -1.0])
    np.testing.assert_array_equal(hi, [1.0, np.inf])
    with pytest.raises(ValueError, match=r"^Clip lower must not exceed upper: lower\[1\] = 3.0 > upper\[1\] = 2.0$"):
        checks.limits("Clip", [0.0, 3.0], 2.0, 2)
    with pytest.raises(ValueError, match=r"^Clip lower must not be inf, got lower\[0\] = inf \(use -inf"):
        checks.limits("Clip", np.inf, np.inf)
    with pytest.raises(ValueError, match=r"^Clip upper must not be -inf, got upper\[2\] = -inf"):
        checks.limits("Clip", -np.inf, [0.0, 1.0, -np.inf], 3)


def test_symmetric_matrix_takes_a_scalar_and_a_tolerance_and_says_why():
    np.testing.assert_array_equal(checks.symmetric_matrix("K", 2.0, 3, scalar=True), 2.0 * np.eye(3))
    a = np.array([[1.0, 2.0], [2.0 + 1e-12, -5.0]])
    np.testing.assert_array_equal(checks.symmetric_matrix("K", a, 2, tol=1e-9), a)
    assert "(not symmetric: max |A - A.T| = 1" in _message(checks.symmetric_matrix, "K", a, 2)
    assert _message(checks.symmetric_matrix, "K", [[1.0, 2.0], [2.5, -5.0]], 2) == (
        "K must be a finite symmetric (2, 2) matrix, got [[1.0, 2.0], [2.5, -5.0]] "
        "(not symmetric: max |A - A.T| = 0.5)")
    assert _message(checks.symmetric_matrix, "K", [[0.0, 1.0], [0.0, 0.0]], 2, tol=1e-9) == (
        "K must be a finite symmetric (2, 2) matrix, got [[0.0, 1.0], [0.0, 0.0]] "
        "(not symmetric: max |A - A.T| = 1 > 1e-09 max |A|)")
    assert _message(checks.symmetric_matrix, "K", np.eye(2), 3, scalar=True) == (
        "K must be a scalar or a finite symmetric (3, 3) matrix, got [[1.0, 0.0], [0.0, 1.0]] (shape (2, 2))")
    assert _message(checks.symmetric_matrix, "K", 1.0, 3).endswith("(shape ())")
    assert "an infinity" in _message(checks.symmetric_matrix, "K", [[np.inf]], 1)


def test_positive_arrays_refuse_zero_negative_nan_and_inf_and_keep_numpy_inputs():
    np.testing.assert_array_equal(checks.positive_array("q", np.float32(0.5)), np.array(0.5))
    np.testing.assert_array_equal(checks.positive_array("q", np.array([1e-300, 2.0])), [1e-300, 2.0])
    for bad, message in (([1.0, 0.0], "q must be positive and finite, got \\[1.0, 0.0\\]"),
                         ([-1.0], "q must be positive and finite"), ([np.nan], "contains NaN"),
                         ([np.inf], "q must be finite"), ("a", "q must be numeric")):
        with pytest.raises(ValueError, match=message):
            checks.positive_array("q", bad)


def test_derived_coefficients_must_be_finite():
    omega = 2 * math.pi * 1e308  # overflows to inf from a finite parameter
    with pytest.raises(ValueError, match=r"Sine frequency must give a finite 2 pi frequency \(rad/s\), got inf"):
        checks.derived_finite("Sine frequency", "2 pi frequency (rad/s)", omega)
    assert checks.derived_finite("f", "what", np.float64(3.0)) == 3.0


def test_matrix_takes_a_scalar_as_isotropic_and_names_the_shape():
    np.testing.assert_array_equal(checks.matrix("K", np.float64(2.0), 3, scalar=True), 2.0 * np.eye(3))
    given = np.arange(9.0).reshape(3, 3)
    got = checks.matrix("K", given, 3)
    np.testing.assert_array_equal(got, given)
    assert got is not given
    with pytest.raises(ValueError, match=r"K must be a finite \(3, 3\) matrix, got 2.0 \(shape \(\)\)"):
        checks.matrix("K", 2.0, 3)
    with pytest.raises(ValueError, match=r"K must be a scalar \(isotropic\) or a finite \(3, 3\) matrix.*shape \(2, 2\)"):
        checks.matrix("K", np.eye(2), 3, scalar=True)
    with pytest.raises(ValueError, match="K must be finite"):
        checks.matrix("K", np.full((3, 3), np.inf), 3)
