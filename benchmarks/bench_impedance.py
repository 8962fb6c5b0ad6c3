"""Impedance estimation: speed of the ImpedanceEstimator block, and what it recovers.

    python -m benchmarks.bench_impedance [--quick] [--draws N]

Speed: updates per second of impedance RLS on the same data (multi-sine
excitation, continuous-model forces with 0.01 N noise, 1 kHz):

* palpate: ``Playback(p), Playback(f) -> ImpedanceEstimator`` in one compiled
  diagram, nothing logged (the two Playback blocks are part of the cost); the
  block as users run it: 21 parameters (K, B, M and the force bias), scaled by
  their prior std, with the eigenvalue floor of ``rls_update``;
* hand-written ``@njit``: the paper's 18-parameter x-parameterization (Eq. 9-11,
  15), the vector update with an explicit 3x3 inverse and symmetrization, no
  allocation per sample: what a person would write for this one estimator;
* filterpy: ``KalmanFilter`` with F = I, Q = 0 used as RLS, one predict/update
  per sample (on fewer samples: it is slow).

Identifiability: relative errors of K, B, M (largest entry error over largest
entry) of the batch estimate over noise draws, for the paper's excitation and
a multi-sine, at 0.003 N and 0.01 N, and the reported standard errors.

Prints a markdown section and writes it to ``benchmarks/results/impedance.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from numba import njit

from palpate.blocks import Playback
from palpate.blocks.paper.estimation import ImpedanceEstimator
from palpate.blocks.paper.impedance import (
    DEFAULT_PRIOR_STD,
    estimate_impedance,
    impedance_from_x,
    impedance_regressor,
)
from palpate.diagrams import Diagram
from tests import impedance_data

HERE = Path(__file__).resolve().parent
T = 1e-3
K_TRUE = np.array([[600.0, 80.0, -40.0], [80.0, 400.0, 30.0], [-40.0, 30.0, 900.0]])
B_TRUE = np.array([[3.0, 0.5, -0.2], [0.5, 2.0, 0.3], [-0.2, 0.3, 4.0]])
M_TRUE = np.array([[0.02, 0.003, -0.002], [0.003, 0.015, 0.001], [-0.002, 0.001, 0.03]])
PAPER = ([[0.8], [0.9], [1.0]], [[5e-5]] * 3)
MULTI = (
    [[1.0, 3.7, 9.1, 21.3, 47.0], [1.3, 4.9, 11.7, 27.1, 43.0], [0.7, 6.1, 14.3, 33.0, 50.0]],
    [[5e-5, 3e-5, 2e-5, 1e-5, 1e-5]] * 3,
)


def excitation(frequencies, amplitudes, n, seed=0):
    return impedance_data.excitation(frequencies, amplitudes, np.arange(n) * T, seed)


def forces(p, dp, ddp, noise_std, seed):
    rng = np.random.default_rng(100 + seed)
    return p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T + noise_std * rng.standard_normal(p.shape)


def relative_error(estimate, truth):
    return float(np.abs(estimate - truth).max() / np.abs(truth).max())


# -- the hand-written loop ---------------------------------------------------------------


@njit(cache=True, nogil=True)
def hand_written_rls(p, f, x, P, r):
    """Textbook vector RLS on the paper's x (Eq. 9-11, 15 corrected); x, P updated in place."""
    n = p.shape[0]
    h = np.zeros((3, 18))
    PhT = np.zeros((18, 3))
    L = np.zeros((18, 3))
    S = np.zeros((3, 3))
    Si = np.zeros((3, 3))
    e = np.zeros(3)
    for k in range(2, n):
        h[:, :] = 0.0
        for lag in range(3):
            c = 6 * lag
            px, py, pz = p[k - lag, 0], p[k - lag, 1], p[k - lag, 2]
            h[0, c], h[0, c + 1], h[0, c + 2] = px, py, pz
            h[1, c + 1], h[1, c + 3], h[1, c + 4] = px, py, pz
            h[2, c + 2], h[2, c + 4], h[2, c + 5] = px, py, pz
        for i in range(3):
            acc = f[k, i] + 2.0 * f[k - 1, i] + f[k - 2, i]
            for j in range(18):
                acc -= h[i, j] * x[j]
            e[i] = acc
        for a in range(18):
            for i in range(3):
                acc = 0.0
                for b in range(18):
                    acc += P[a, b] * h[i, b]
                PhT[a, i] = acc
        for i in range(3):
            for j in range(3):
                acc = r if i == j else 0.0
                for b in range(18):
                    acc += h[i, b] * PhT[b, j]
                S[i, j] = acc
        det = (S[0, 0] * (S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1])
               - S[0, 1] * (S[1, 0] * S[2, 2] - S[1, 2] * S[2, 0])
               + S[0, 2] * (S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]))
        Si[0, 0] = (S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]) / det
        Si[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / det
        Si[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / det
        Si[1, 0] = (S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]) / det
        Si[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
        Si[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
        Si[2, 0] = (S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]) / det
        Si[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
        Si[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
        for a in range(18):
            for j in range(3):
                L[a, j] = PhT[a, 0] * Si[0, j] + PhT[a, 1] * Si[1, j] + PhT[a, 2] * Si[2, j]
            x[a] += L[a, 0] * e[0] + L[a, 1] * e[1] + L[a, 2] * e[2]
        for a in range(18):
            for b in range(a, 18):
                v = P[a, b] - (L[a, 0] * PhT[b, 0] + L[a, 1] * PhT[b, 1] + L[a, 2] * PhT[b, 2])
                w = P[b, a] - (L[b, 0] * PhT[a, 0] + L[b, 1] * PhT[a, 1] + L[b, 2] * PhT[a, 2])
                P[a, b] = P[b, a] = 0.5 * (v + w)


def prior_covariance_x():
    """The block's prior (independent entries of K, B, M) mapped to x by Eq. (B3)."""
    J = np.zeros((18, 18))
    for i in range(6):
        J[i, [i, 6 + i, 12 + i]] = [1.0, 2.0 / T, 4.0 / T**2]
        J[6 + i, [i, 12 + i]] = [2.0, -8.0 / T**2]
        J[12 + i, [i, 6 + i, 12 + i]] = [1.0, -2.0 / T, 4.0 / T**2]
    return J @ np.diag(np.repeat(np.square(DEFAULT_PRIOR_STD), 6)) @ J.T


def time_best(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def speed(n, n_filterpy, repeat):
    noise = 0.01
    p, dp, ddp = excitation(*MULTI, n)
    f = forces(p, dp, ddp, noise, seed=0)
    r = 16.0 * noise**2

    d = Diagram(dt=T)
    d.add("pos", Playback(p))
    d.add("force", Playback(f))
    d.add("est", ImpedanceEstimator(T, force_noise_std=noise))
    d.connect("pos.y", "est.p")
    d.connect("force.y", "est.f")
    t0 = time.perf_counter()
    sim = d.compile(log=None)
    compile_s = time.perf_counter() - t0

    def run_diagram():
        sim.reset()
        sim.run(steps=n + 1, log=None, progress=False)
        return sim.read("est.K").reshape(3, 3)

    run_diagram()
    t_diagram, K_diagram = time_best(run_diagram, repeat)

    P0 = prior_covariance_x()

    def run_hand():
        x, P = np.zeros(18), P0.copy()
        hand_written_rls(p, f, x, P, r)
        return impedance_from_x(x, T)[0]

    hand_written_rls(p[:10], f[:10], np.zeros(18), P0.copy(), r)
    t_hand, K_hand = time_best(run_hand, repeat)

    from filterpy.kalman import KalmanFilter

    def run_filterpy():
        kf = KalmanFilter(dim_x=18, dim_z=3)
        kf.x = np.zeros((18, 1))
        kf.P = np.diag(np.repeat(np.square(DEFAULT_PRIOR_STD), 6))
        kf.F = np.eye(18)
        kf.Q = np.zeros((18, 18))
        kf.R = r * np.eye(3)
        for k in range(2, n_filterpy):
            h = impedance_regressor(p[k], p[k - 1], p[k - 2], T)
            kf.predict()
            kf.update((f[k] + 2 * f[k - 1] + f[k - 2])[:, None], H=h)
        q = kf.x.ravel()
        K = np.empty((3, 3))
        for i, (a, b) in enumerate([(0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2)]):
            K[a, b] = K[b, a] = q[i]
        return K

    t_filterpy, K_filterpy = time_best(run_filterpy, 1)
    sim.reset()
    sim.run(steps=n_filterpy + 1, log=None, progress=False)
    K_diagram_short = sim.read("est.K").reshape(3, 3)
    return dict(
        n=n,
        n_filterpy=n_filterpy,
        compile_s=compile_s,
        diagram=(n - 2) / t_diagram,
        hand=(n - 2) / t_hand,
        filterpy=(n_filterpy - 2) / t_filterpy,
        K_err_diagram=relative_error(K_diagram, K_TRUE),
        K_err_hand=relative_error(K_hand, K_TRUE),
        K_diff_hand=relative_error(K_hand, K_diagram),
        K_diff_filterpy=relative_error(K_filterpy, K_diagram_short),
    )


def identifiability(draws, duration):
    n = int(round(duration / T))
    rows = []
    for name, exc in (("paper: 0.1 mm p-p, 0.8/0.9/1.0 Hz on x/y/z", PAPER),
                      ("multi-sine: 5 per axis, 0.7-50 Hz", MULTI)):
        for noise in (0.003, 0.01):
            errors, stds, identified = [], [], []
            for seed in range(draws):
                p, dp, ddp = excitation(*exc, n, seed=seed)
                est = estimate_impedance(p, forces(p, dp, ddp, noise, seed), T)
                errors.append([relative_error(est.K, K_TRUE), relative_error(est.B, B_TRUE), relative_error(est.M, M_TRUE)])
                stds.append([est.K_std.max() / np.abs(K_TRUE).max(), est.B_std.max() / np.abs(B_TRUE).max(),
                             est.M_std.max() / np.abs(M_TRUE).max()])
                identified.append([est.identified(0.1)[m].all() for m in "KBM"])
            rows.append((name, noise, np.mean(errors, 0), np.max(errors, 0), np.mean(stds, 0), np.mean(identified, 0)))
    return rows


def markdown(sp, ident, draws, duration):
    lines = [
        "## Impedance estimation (blocks/impedance.py, blocks/estimation.py)",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}; 1-minute load average {sp['load'][0]:.2f} before the speed runs and "
        f"{sp['load'][1]:.2f} after them (a value well above 1 means another process shared the machine). "
        f"Data: multi-sine excitation, continuous-model forces + 0.01 N noise, 1 kHz, {sp['n']:,} samples "
        f"(filterpy: {sp['n_filterpy']:,}). Best of the timed runs; compile (or cache load) of the diagram: "
        f"{sp['compile_s']:.1f} s.",
        "",
        "| implementation | updates/s | speed vs palpate | K vs palpate on the same samples |",
        "|---|---:|---:|---:|",
        f"| palpate: Playback x2 -> ImpedanceEstimator, compiled diagram | {sp['diagram']:,.0f} | 1.00 | - |",
        f"| hand-written @njit 18-parameter RLS (paper's x, vector update) | {sp['hand']:,.0f} | {sp['hand'] / sp['diagram']:.2f} | {sp['K_diff_hand']:.1e} |",
        f"| filterpy KalmanFilter as RLS (F = I, Q = 0), {sp['n_filterpy']:,} samples | {sp['filterpy']:,.0f} | {sp['filterpy'] / sp['diagram']:.4f} | {sp['K_diff_filterpy']:.1e} |",
        "",
        "K agreement: largest entry difference over the largest |K| (same prior and weights; the block also "
        "estimates the force bias, which moves K by a few 1e-9 here; it solves in "
        f"q = [vech K, vech B, vech M], the others in the paper's x). K error of palpate against the true K after "
        f"{sp['n']:,} samples: {100 * sp['K_err_diagram']:.2f} % of its largest entry.",
        "",
        f"### What the batch estimate recovers ({draws} noise draws, {duration:g} s at 1 kHz)",
        "",
        "Error = largest entry error / largest true entry; std = largest reported standard error / largest true entry; "
        "identified = fraction of draws where every entry's std <= 10 % of the matrix's largest entry.",
        "",
        "| excitation | noise | K err mean / max | B err mean / max | M err mean / max | std K / B / M | identified K / B / M |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, noise, mean, worst, std, ident_frac in ident:
        cells = " | ".join(f"{100 * m:.2f} / {100 * w:.2f} %" for m, w in zip(mean, worst))
        stds = " / ".join(f"{100 * s:.2g} %" for s in std)
        idf = " / ".join(f"{v:.0%}" for v in ident_frac)
        lines.append(f"| {name} | {noise:g} N | {cells} | {stds} | {idf} |")
    lines += [
        "",
        "Under the paper's excitation M is not identified (its std is the prior's 0.1 kg, i.e. > 300 % of the largest "
        "true entry): one frequency per axis shows only K - w^2 M, and the reported K std includes w^2 x 0.1 kg. "
        "The ~1.5 % M error under the multi-sine is the bilinear model's own warping at 50 Hz, not noise.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples and draws")
    ap.add_argument("--draws", type=int, default=None, help="noise draws per identifiability cell")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "impedance.md")
    args = ap.parse_args(argv)
    n = 50_000 if args.quick else 200_000
    draws = args.draws or (3 if args.quick else 20)
    load_before = os.getloadavg()[0]
    sp = speed(n, 2_000 if args.quick else 10_000, repeat=2 if args.quick else 5)
    sp["load"] = (load_before, os.getloadavg()[0])
    ident = identifiability(draws, 20.0)
    text = markdown(sp, ident, draws, 20.0)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
