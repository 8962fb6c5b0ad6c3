"""Per-call wall times of a Python callable, the measurement bench_step and bench_realtime share."""

from __future__ import annotations

import time

import numpy as np

CALLS, WARMUP = 20_000, 2_000
"""Timed calls, after this many untimed ones (compiles, caches and branch predictors settle)."""


def call_times_us(call) -> np.ndarray:
    """``call()`` WARMUP times untimed, then CALLS times each timed by ``time.perf_counter_ns``, in µs."""
    for _ in range(WARMUP):
        call()
    times = np.empty(CALLS)
    clock = time.perf_counter_ns
    for i in range(CALLS):
        t0 = clock()
        call()
        times[i] = clock() - t0
    times /= 1e3
    return times
