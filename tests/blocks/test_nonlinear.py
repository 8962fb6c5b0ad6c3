"""RateLimiter, DeadZone, Quantizer and Relay against closed forms, plain loops and numpy, over many inputs per run."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from palpate.blocks import DeadZone, DiscreteIntegrator, Quantizer, RateLimiter, Relay
from palpate.blocks.testing import run_block

SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
DT = 0.01


def signal(seed, n=400, width=1, scale=3.0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(scale=scale * 0.3, size=(n, width)), axis=0) + rng.normal(scale=scale, size=(n, width))


@SETTINGS
@given(rising=st.floats(0.0, 50.0), falling=st.floats(-50.0, 0.0), seed=st.integers(0, 2**16),
       initial=st.one_of(st.none(), st.floats(-5, 5)))
def test_rate_limiter_is_the_clipped_recursion(rising, falling, seed, initial):
    u = signal(seed)
    y = run_block(RateLimiter(rising, falling, initial=initial), {"u": u}, dt=DT).outputs["y"][:, 0]
    prev = u[0, 0] if initial is None else initial
    expected = []
    for uk in u[:, 0]:
        prev = prev + min(max(uk - prev, falling * DT), rising * DT)
        expected.append(prev)
    np.testing.assert_array_equal(y, expected)
    assert np.all(np.diff(y) <= rising * DT * (1 + 1e-12) + 1e-12)
    assert np.all(np.diff(y) >= falling * DT * (1 + 1e-12) - 1e-12)


def test_rate_limiter_rates_are_per_second_at_the_blocks_period():
    u = np.full((50, 2), 10.0)
    run = run_block(RateLimiter([1.0, 2.0], [-1.0, -1.0], initial=0.0, rate=5), {"u": u}, dt=DT)
    y = run.outputs["y"]
    np.testing.assert_allclose(y[45], [10 * 0.05, 10 * 0.1])     # 10 due ticks of 0.05 s


@SETTINGS
@given(lower=st.floats(-5, 0), width=st.floats(0, 5), seed=st.integers(0, 2**16))
def test_dead_zone_is_the_shifted_closed_form(lower, width, seed):
    upper = lower + width
    u = signal(seed, width=3)
    y = run_block(DeadZone(lower, upper), {"u": u}).outputs["y"]
    expected = np.where(u > upper, u - upper, np.where(u < lower, u - lower, 0.0))
    np.testing.assert_array_equal(y, expected)


@SETTINGS
@given(step=st.floats(1e-3, 10.0), seed=st.integers(0, 2**16))
def test_quantizer_equals_numpy_round(step, seed):
    u = signal(seed, width=2)
    halves = (np.arange(-20, 20) + 0.5)[:, None] * step * np.ones((1, 2))     # ties: half to even
    u = np.vstack([u, halves])
    y = run_block(Quantizer(step), {"u": u}).outputs["y"]
    np.testing.assert_array_equal(y, step * np.round(u / step))


@SETTINGS
@given(off=st.floats(-2, 2), gap=st.floats(0, 2), seed=st.integers(0, 2**16))
def test_relay_follows_its_hysteresis_loop(off, gap, seed):
    on = off + gap
    u = signal(seed, scale=2.0)
    y = run_block(Relay(on, off, on_value=5.0, off_value=-1.0), {"u": u}).outputs["y"][:, 0]
    state, expected = False, []
    for uk in u[:, 0]:
        if uk >= on:
            state = True
        elif uk <= off:
            state = False
        expected.append(5.0 if state else -1.0)
    np.testing.assert_array_equal(y, expected)


@pytest.mark.parametrize("make, match", [
    (lambda: RateLimiter(-1.0, -1.0), r"RateLimiter rising must be >= 0"),
    (lambda: RateLimiter(1.0, 1.0), r"RateLimiter falling must be <= 0"),
    (lambda: RateLimiter(1.0, -1.0, initial=np.inf), "RateLimiter initial must be finite"),
    (lambda: RateLimiter([1.0, 2.0], -1.0, initial=[0.0, 0.0, 0.0]), "RateLimiter: per-channel vectors disagree"),
    (lambda: DeadZone(1.0, -1.0), "DeadZone lower must not exceed upper"),
    (lambda: DeadZone(-np.inf, 1.0), "DeadZone lower must be finite"),
    (lambda: Quantizer(0.0), "Quantizer step must be positive and finite"),
    (lambda: Quantizer("a"), "Quantizer step must be numeric"),
    (lambda: Relay(on=0.0, off=1.0), "Relay off must not exceed on"),
    (lambda: Relay(on=1.0, off=0.0, on_value=np.nan), "Relay on_value"),
    (lambda: DiscreteIntegrator(kt=2.0), "DiscreteIntegrator kt applies with track=True only"),
    (lambda: DiscreteIntegrator(track=True, kt=-2.0), "DiscreteIntegrator kt must be >= 0"),
    (lambda: DiscreteIntegrator(reset="no"), "DiscreteIntegrator reset must be True or False"),
])
def test_bad_input_names_the_block_and_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()
