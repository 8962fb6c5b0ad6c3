"""Delay against the shifted sequence, with hypothesis over n, width and rate."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from palpate.blocks import Delay
from palpate.blocks.testing import run_block


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(0, 25), width=st.integers(1, 3), seed=st.integers(0, 2**16))
def test_delay_is_the_input_shifted_by_n(n, width, seed):
    u = np.random.default_rng(seed).normal(size=(120, width))
    initial = np.arange(width) + 0.5
    y = run_block(Delay(n, initial=initial), {"u": u}).outputs["y"]
    expected = np.vstack([np.tile(initial, (n, 1)), u])[:120]
    np.testing.assert_array_equal(y, expected)


def test_delay_counts_its_own_samples_and_breaks_loops():
    block = Delay(3, rate=2)
    assert not block.has_feedthrough("u", "y") and Delay(0).has_feedthrough("u", "y")
    u = np.arange(20.0).reshape(-1, 1)
    y = run_block(block, {"u": u}).outputs["y"][:, 0]
    np.testing.assert_array_equal(y[::2], [0, 0, 0, 0, 2, 4, 6, 8, 10, 12])


@pytest.mark.parametrize("kw, match", [
    (dict(n=-1), "Delay n must be an integer from 0"),
    (dict(n=2.5), "Delay n must be an integer"),
    (dict(n=2, initial=np.nan), "Delay initial"),
    (dict(n=2, initial=[1.0, 2.0], width=3), "Delay initial has 2 entries but width=3"),
])
def test_bad_delays_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Delay(**kw)
