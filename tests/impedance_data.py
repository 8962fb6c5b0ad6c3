"""Excitation for impedance tests and benchmarks: sums of sines with their analytic derivatives."""

import numpy as np


def excitation(frequencies, amplitudes, t, seed=0):
    """Positions (m) and their exact first and second derivatives at times ``t`` (s), shape (len(t), 3).

    Axis i is ``sum_j a_ij sin(2 pi f_ij t + phi_ij)``; one frequency per axis has
    phase 0, several have phases drawn uniformly from ``seed``.
    """
    rng = np.random.default_rng(seed)
    p, dp, ddp = (np.zeros((t.size, 3)) for _ in range(3))
    for axis in range(3):
        freqs = frequencies[axis]
        phases = np.zeros(1) if len(freqs) == 1 else rng.uniform(0, 2 * np.pi, len(freqs))
        for f, a, ph in zip(freqs, amplitudes[axis], phases):
            w = 2 * np.pi * f
            p[:, axis] += a * np.sin(w * t + ph)
            dp[:, axis] += a * w * np.cos(w * t + ph)
            ddp[:, axis] -= a * w * w * np.sin(w * t + ph)
    return p, dp, ddp
