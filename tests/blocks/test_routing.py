"""Mux, Demux and Selector against numpy concatenate, split and fancy indexing on random data."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from palpate.blocks.routing import Demux, Mux, Selector
from palpate.blocks.sources import Playback
from tests import padding
from palpate.diagrams import DiagramError


def run_on_data(block, datasets, steps=None):
    """Feed each array of ``datasets`` (rows = ticks) through a Playback into the block's inputs in order."""
    return padding.play(block, datasets, "sources", 0.01, steps)


# -- Mux ----------------------------------------------------------------------------


@settings(max_examples=25)
@given(st.lists(st.tuples(st.integers(1, 5), st.booleans()), min_size=1, max_size=5), st.integers(0, 2**32 - 1))
def test_mux_against_numpy_concatenate(ports, seed):
    rng = np.random.default_rng(seed)
    widths = [w for w, _ in ports]
    declared = [w if fixed else None for w, fixed in ports]
    data = [rng.normal(size=(7, w)) for w in widths]
    _, res = run_on_data(Mux(declared), data)
    np.testing.assert_array_equal(res["b.y"], np.concatenate(data, axis=1))


def test_mux_with_a_count_inherits_every_width():
    rng = np.random.default_rng(4)
    data = [rng.normal(size=(3, w)) for w in (2, 1, 4)]
    _, res = run_on_data(Mux(3), data)
    assert list(Mux(3).inputs) == ["u1", "u2", "u3"]
    np.testing.assert_array_equal(res["b.y"], np.hstack(data))


def test_mux_declared_width_is_checked():
    with pytest.raises(DiagramError, match="src_u2.y has width 3 but b.u2 expects width 2"):
        run_on_data(Mux([None, 2]), [np.zeros((1, 1)), np.zeros((1, 3))])


@pytest.mark.parametrize("widths, message", [
    ([], r"Mux widths must name at least one port"),
    ([2, 0], r"Mux widths\[1\] must be a positive integer or None"),
    ([1.5], r"Mux widths\[0\] must be a positive integer or None"),
    (0, r"Mux widths: the number of ports must be a positive integer"),
    ("ab", r"Mux widths\[0\] must be"),
])
def test_mux_bad_widths_name_the_field(widths, message):
    with pytest.raises(ValueError, match=message):
        Mux(widths)


# -- Demux --------------------------------------------------------------------------


@settings(max_examples=25)
@given(st.lists(st.integers(1, 5), min_size=1, max_size=5), st.integers(0, 2**32 - 1))
def test_demux_against_numpy_split(widths, seed):
    u = np.random.default_rng(seed).normal(size=(6, sum(widths)))
    _, res = run_on_data(Demux(widths), [u])
    parts = np.split(u, np.cumsum(widths)[:-1], axis=1)
    for i, part in enumerate(parts):
        np.testing.assert_array_equal(res[f"b.y{i + 1}"], part)


def test_demux_with_a_count_splits_an_inherited_width_equally():
    u = np.random.default_rng(5).normal(size=(4, 6))
    _, res = run_on_data(Demux(3), [u])
    for i, part in enumerate(np.split(u, 3, axis=1)):
        np.testing.assert_array_equal(res[f"b.y{i + 1}"], part)
    with pytest.raises(ValueError, match="Demux widths: an input of width 6 does not split into 4 equal outputs"):
        run_on_data(Demux(4), [u])


def test_demux_input_width_is_the_sum_of_widths():
    with pytest.raises(DiagramError, match="src_u.y has width 4 but b.u expects width 5"):
        run_on_data(Demux([2, 3]), [np.zeros((1, 4))])
    with pytest.raises(ValueError, match=r"Demux widths\[0\] must be a positive integer, got None"):
        Demux([None, 2])


def test_mux_then_demux_round_trips():
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(5, 2)), rng.normal(size=(5, 3))
    d = padding.diagram(0.01, "sources")
    d.add("a", Playback(a))
    d.add("b", Playback(b))
    d.add("mux", Mux([None, None]))
    d.add("demux", Demux([2, 3]))
    d.connect("a.y", "mux.u1")
    d.connect("b.y", "mux.u2")
    d.connect("mux.y", "demux.u")
    res = d.compile().run(steps=5)
    np.testing.assert_array_equal(res["demux.y1"], a)
    np.testing.assert_array_equal(res["demux.y2"], b)


# -- Selector -------------------------------------------------------------------


@st.composite
def selections(draw):
    width = draw(st.integers(1, 8))
    indices = draw(st.lists(st.integers(-width, width - 1), min_size=1, max_size=10))
    return width, indices, draw(st.booleans())


@settings(max_examples=25)
@given(selections(), st.integers(0, 2**32 - 1))
def test_selector_against_numpy_indexing(selection, seed):
    width, indices, declare = selection
    u = np.random.default_rng(seed).normal(size=(5, width))
    block = Selector(indices, input_width=width if declare else None)
    sim, res = run_on_data(block, [u])
    np.testing.assert_array_equal(res["b.y"], u[:, indices])
    # lti() of the compiled block: y = D u with D the selection matrix
    np.testing.assert_array_equal(u @ sim.block("b").lti()[3].T, u[:, indices])


def test_selector_index_out_of_range_known_at_construction():
    with pytest.raises(ValueError, match=r"Selector indices out of range for an input of width 3: indices\[1\] = 3"):
        Selector([0, 3], input_width=3)
    with pytest.raises(ValueError, match=r"indices\[0\] = -4"):
        Selector([-4], input_width=3)


def test_selector_index_out_of_range_caught_at_compile():
    with pytest.raises(DiagramError, match=r"block 'b' \(Selector\): Selector indices out of range for an input "
                                           r"of width 2: indices\[2\] = 5 \(valid: -2 \.\. 1\)"):
        run_on_data(Selector([0, 1, 5]), [np.zeros((1, 2))])


@pytest.mark.parametrize("indices, message", [
    ([], "Selector indices must name at least one element"),
    ([0, 1.5], r"Selector indices\[1\] must be an integer"),
    ([True], r"Selector indices\[0\] must be an integer"),
    (None, "Selector indices must be a sequence of integers"),
])
def test_selector_bad_indices_name_the_field(indices, message):
    with pytest.raises(ValueError, match=message):
        Selector(indices)


def test_selector_set_param_without_recompiling():
    u = np.arange(12.0).reshape(3, 4)
    sim, res = run_on_data(Selector([0, 1]), [u])
    np.testing.assert_array_equal(res["b.y"], u[:, [0, 1]])
    sim.set_param("b.indices", [3, -2])
    sim.reset()
    np.testing.assert_array_equal(sim.run(steps=3)["b.y"], u[:, [3, -2]])
    with pytest.raises(ValueError, match=r"indices\[0\] = 4"):
        sim.set_param("b.indices", [4, 0])
    np.testing.assert_array_equal(sim.get_param("b.indices"), [3, -2])


def test_mux_and_demux_lti_are_identities():
    rng = np.random.default_rng(7)
    data = [rng.normal(size=(2, 2)), rng.normal(size=(2, 3))]
    sim, _ = run_on_data(Mux([None, None]), data)
    A, B, C, D, dt = sim.block("b").lti()
    assert A.shape == (0, 0) and B.shape == (0, 5) and C.shape == (5, 0) and dt is None
    np.testing.assert_array_equal(D, np.eye(5))
    np.testing.assert_array_equal(Demux([1, 2]).lti()[3], np.eye(3))
    with pytest.raises(ValueError, match="Mux.lti\\(\\): the width of 'y' is inherited and not known yet"):
        Mux(2).lti()
    with pytest.raises(ValueError, match="Selector.lti\\(\\): the width of 'u' is inherited"):
        Selector([0]).lti()
