"""Arithmetic blocks against numpy on random data played back through the diagram."""

from functools import reduce

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from palpate.blocks.math import Gain, Product, Saturation, Sum
from palpate.blocks.sources import Playback
from tests import padding
from palpate.diagrams import DiagramError


def run_on_data(block, datasets, steps=None, check_finite=None):
    """Feed each array of ``datasets`` (rows = ticks) through a Playback into inputs u1, u2, ... (or u)."""
    return padding.play(block, datasets, "sources", 0.01, steps, check_finite=check_finite)


# -- Gain and Sum -----------------------------------------------------------------


def test_scalar_and_matrix_gain_against_numpy():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(10, 3))
    M = rng.normal(size=(2, 3))
    _, res = run_on_data(Gain(-2.5), [u])
    np.testing.assert_allclose(res["b.y"], -2.5 * u, rtol=1e-15)
    _, res = run_on_data(Gain(M), [u])
    np.testing.assert_allclose(res["b.y"], u @ M.T, rtol=1e-12, atol=1e-14)


def test_gain_rejects_a_vector():
    with pytest.raises(ValueError, match="Gain gain must be a scalar or a 2-D matrix"):
        Gain([1.0, 2.0])


@settings(max_examples=25)
@given(st.text("+-", min_size=1, max_size=4), st.integers(1, 5), st.integers(0, 2**32 - 1))
def test_sum_against_numpy(signs, width, seed):
    rng = np.random.default_rng(seed)
    data = [rng.normal(size=(6, width)) for _ in signs]
    _, res = run_on_data(Sum(signs), data)
    expected = sum((1.0 if s == "+" else -1.0) * x for s, x in zip(signs, data))
    np.testing.assert_allclose(res["b.y"], expected, rtol=1e-12, atol=1e-12)


def test_sum_of_unequal_widths_is_an_error():
    with pytest.raises(DiagramError, match=r"block 'b' \(Sum\): inputs u1, u2 must have the width of y \(2\); got u1: 2, u2: 3"):
        run_on_data(Sum("+-"), [np.zeros((2, 2)), np.zeros((2, 3))])


# -- Product ----------------------------------------------------------------------


def numpy_product(ops, data):
    with np.errstate(divide="ignore", invalid="ignore"):
        return reduce(lambda acc, pair: acc * pair[1] if pair[0] == "*" else acc / pair[1],
                      zip(ops, data), np.ones_like(data[0]))


@settings(max_examples=25)
@given(st.text("*/", min_size=1, max_size=4), st.integers(1, 6), st.integers(1, 8), st.integers(0, 2**32 - 1))
def test_product_against_numpy(ops, width, rows, seed):
    rng = np.random.default_rng(seed)
    data = [rng.normal(size=(rows, width)) * rng.choice([0.01, 1.0, 100.0]) for _ in ops]
    _, res = run_on_data(Product(ops=ops), data)
    np.testing.assert_allclose(res["b.y"], numpy_product(ops, data), rtol=1e-14, atol=0)


def test_product_division_by_zero_is_ieee_like_numpy():
    u1 = np.array([[1.0, -1.0, 0.0, np.inf, 2.0, -3.0, -np.inf]])
    u2 = np.array([[0.0, 0.0, 0.0, 0.0, -0.0, -0.0, -0.0]])
    _, res = run_on_data(Product("*/"), [u1, u2], check_finite=False)
    np.testing.assert_array_equal(res["b.y"], numpy_product("*/", [u1, u2]))
    _, res = run_on_data(Product("/"), [u2], check_finite=False)
    np.testing.assert_array_equal(res["b.y"], numpy_product("/", [u2]))


def test_product_default_and_count():
    assert Product().ops == "**"
    assert Product(3).ops == "***"
    assert Product("*/").ops == "*/"
    assert list(Product(ops="/**").inputs) == ["u1", "u2", "u3"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(ops="*x"), "Product ops must be"),
        (dict(ops=""), "Product ops must be"),
        (dict(n_inputs=0), "Product n_inputs must be a positive integer"),
        (dict(n_inputs=3, ops="*/"), "Product n_inputs=3 does not match ops"),
    ],
)
def test_product_bad_arguments_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Product(**kwargs)


def test_product_of_unequal_widths_is_an_error_at_compile():
    with pytest.raises(DiagramError, match=r"block 'b' \(Product\): inputs u1, u2 must have the width of y \(3\); got u1: 3, u2: 2"):
        run_on_data(Product(2), [np.zeros((2, 3)), np.zeros((2, 2))])


# -- Saturation -------------------------------------------------------------------


@st.composite
def bounds(draw):
    width = draw(st.integers(1, 6))
    finite = st.floats(-5, 5, allow_nan=False)
    kind = draw(st.sampled_from(["scalar", "vector", "mixed"]))
    if kind == "scalar":
        lo, hi = sorted([draw(finite), draw(finite)])
        return width, lo, hi
    lo = np.array(draw(st.lists(finite | st.just(-np.inf), min_size=width, max_size=width)))
    gap = np.array(draw(st.lists(st.floats(0, 3) | st.just(np.inf), min_size=width, max_size=width)))
    with np.errstate(invalid="ignore"):
        hi = np.where(np.isneginf(lo), gap - 1.0, lo + gap)  # keeps upper >= lower when lower is -inf
    if kind == "mixed":
        return width, float(np.min(lo)), hi
    return width, lo, hi


@settings(max_examples=25)
@given(bounds(), st.integers(0, 2**32 - 1))
def test_saturation_against_numpy_clip(bound, seed):
    width, lo, hi = bound
    u = np.random.default_rng(seed).normal(size=(12, width)) * 4
    _, res = run_on_data(Saturation(lo, hi), [u])
    np.testing.assert_array_equal(res["b.y"], np.clip(u, lo, hi))


def test_saturation_passes_nan_and_defaults_are_unbounded():
    # parameters (so Playback data) refuse NaN: make one inside the diagram as 0 / 0
    d = padding.diagram(0.01, "sources")
    d.add("num", Playback([[0.0, -1e300, 1e300]]))
    d.add("den", Playback([[0.0, 1.0, 1.0]]))
    d.add("div", Product("*/"))
    d.add("b", Saturation(-1.0, 1.0))
    d.add("free", Saturation())
    d.connect("num.y", "div.u1")
    d.connect("den.y", "div.u2")
    d.connect("div.y", "b.u", "free.u")
    res = d.compile().run(steps=1, check_finite=False)
    np.testing.assert_array_equal(res["b.y"], [[np.nan, -1.0, 1.0]])
    np.testing.assert_array_equal(res["free.y"], [[np.nan, -1e300, 1e300]])


def test_saturation_lower_above_upper_is_a_value_error():
    with pytest.raises(ValueError, match=r"Saturation lower must not exceed upper: lower\[0\] = 2.0 > upper\[0\] = 1.0"):
        Saturation(2.0, 1.0)
    with pytest.raises(ValueError, match=r"lower\[2\] = 3.0 > upper\[2\] = 0.5"):
        Saturation([0.0, 0.0, 3.0], 0.5)
    with pytest.raises(ValueError, match="Saturation lower has 2 entries but upper has 3"):
        Saturation([0.0, 1.0], [1.0, 2.0, 3.0])


def test_saturation_set_param_checks_the_bounds():
    sim, _ = run_on_data(Saturation(-1.0, 1.0), [np.array([[0.5, 2.0]])])
    sim.set_param("b.upper", 0.25)
    sim.reset()
    np.testing.assert_array_equal(sim.run(steps=1)["b.y"], [[0.25, 0.25]])
    with pytest.raises(ValueError, match="Saturation lower must not exceed upper"):
        sim.set_param("b.lower", 0.5)
    assert sim.get_param("b.lower") == -1.0


def test_saturation_vector_bounds_fix_the_width():
    with pytest.raises(DiagramError, match="src_u.y has width 2 but b.u expects width 3"):
        run_on_data(Saturation([0.0, 0.0, 0.0], 1.0), [np.zeros((1, 2))])


@pytest.mark.parametrize("lower, upper, match", [
    (np.inf, np.inf, r"Saturation lower must not be inf, got lower\[0\] = inf"),
    (-np.inf, -np.inf, r"Saturation upper must not be -inf, got upper\[0\] = -inf"),
    ([0.0, np.inf], [1.0, np.inf], r"Saturation lower must not be inf, got lower\[1\] = inf"),
    (1.0, 0.5, r"lower\[0\] = 1.0 > upper\[0\] = 0.5"),
])
def test_saturation_bounds_that_clip_to_infinity_or_cross_are_refused(lower, upper, match):
    with pytest.raises(ValueError, match=match):
        Saturation(lower, upper)


def test_equal_and_one_sided_saturation_bounds_are_legal():
    from palpate.blocks.testing import run_block

    u = np.array([[-2.0], [0.5], [3.0]])
    np.testing.assert_array_equal(run_block(Saturation(0.5, 0.5), {"u": u}).outputs["y"], np.full((3, 1), 0.5))
    np.testing.assert_array_equal(run_block(Saturation(-np.inf, 1.0), {"u": u}).outputs["y"][:, 0], [-2.0, 0.5, 1.0])
