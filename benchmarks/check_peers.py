"""Run every W1/W2 implementation, print agreement and time.

    python -m benchmarks.check_peers            # default sizes (a few minutes)
    python -m benchmarks.check_peers --quick    # small sizes (well under a minute)
    python -m benchmarks.check_peers --peers bdsim pathsim --w2-blocks 10 100

For each implementation: the largest absolute difference to the hand-fused
loop over the same ticks, the largest relative difference over samples where
the hand-fused value is not near underflow (|y| > 1e-250), the build time (peers: constructing the
model, once) and the run time (``time.perf_counter``, best of a few repeats,
numba compilation excluded by a warm-up call).  The slow peers run W2 on fewer
ticks (see ``W2_TICKS``); their per-block-tick cost is reported so the sizes
compare.  At large N and few ticks the last block's output is still exactly
zero (the chain delays the sine by about N x 3.2 ms), so W2 also checks an
intermediate block (``TAP``) against a hand-fused chain of that length.

The functions :func:`best_time`, :func:`measure_w1` and :func:`measure_w2`
return plain dicts so ``benchmarks/run.py`` can reuse them.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Callable

import numpy as np

from benchmarks import hand_fused as H
from benchmarks import peers as P
from benchmarks import workloads as W

#: ticks used for W2 per peer and N (None: skipped, with the reason).
W2_TICKS: dict[str, dict[int, int | None]] = {
    "hand_fused": {10: 10_000, 100: 10_000, 1000: 10_000},
    "reference": {10: 10_000, 100: 10_000, 1000: 10_000},
    "bdsim": {10: 10_000, 100: 1_000, 1000: 100},
    "pathsim": {10: 10_000, 100: 200, 1000: 3},
    "python-control": {10: 1_000, 100: 10, 1000: None},
    "python-control-flat": {10: 10_000, 100: 10_000, 1000: None},
}
QUICK_W2_TICKS: dict[str, dict[int, int | None]] = {
    "hand_fused": {10: 10_000, 100: 10_000, 1000: 10_000},
    "reference": {10: 10_000, 100: 10_000, 1000: 10_000},
    "bdsim": {10: 1_000, 100: 100, 1000: 10},
    "pathsim": {10: 1_000, 100: 30, 1000: 2},
    "python-control": {10: 200, 100: None, 1000: None},
    "python-control-flat": {10: 1_000, 100: None, 1000: None},
}
SKIP_REASON = {
    "python-control": ("interconnect build grows faster than N^2 (N=10 0.03 s, "
                       "N=100 9-14 s); N=1000 not attempted"),
    "python-control-flat": "needs the same interconnect build; N=1000 not attempted",
}
TAP = 9          # intermediate block checked in W2 (block 10 of the chain)

#: W1 peers: name -> prepare() -> run(n_ticks)
W1_PEERS: dict[str, Callable[[], Callable[[int], np.ndarray]]] = {
    "bdsim": P.prepare_w1_bdsim,
    "pathsim": P.prepare_w1_pathsim,
    "python-control": P.prepare_w1_control,
    "python-control-flat": lambda: P.prepare_w1_control(flatten=True),
}
#: W2 peers: name -> prepare(n_blocks, tap) -> run(n_ticks)
W2_PEERS: dict[str, Callable[..., Callable[[int], np.ndarray]]] = {
    "bdsim": lambda n, tap=None: P.prepare_w2_bdsim(n, tap=tap),
    "pathsim": lambda n, tap=None: P.prepare_w2_pathsim(n, tap=tap),
    "python-control": lambda n, tap=None: P.prepare_w2_control(n, tap=tap),
    "python-control-flat": lambda n, tap=None: P.prepare_w2_control(
        n, flatten=True, tap=tap),
}


def best_time(fn: Callable[[], np.ndarray], repeats: int = 3,
              budget_s: float = 15.0) -> tuple[float, np.ndarray]:
    """Best wall time of ``fn()`` over up to ``repeats`` calls.

    Stops repeating once the calls so far have used ``budget_s`` (at least
    one call always runs).  Returns ``(best seconds, last result)``.
    """
    best, spent, out = np.inf, 0.0, None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best, spent = min(best, dt), spent + dt
        if spent >= budget_s:
            break
    return best, out


def _diffs(y: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    y = np.asarray(y, dtype=float)
    if y.shape != ref.shape:
        raise AssertionError(f"shape {y.shape} != reference shape {ref.shape}")
    d = np.abs(y - ref)
    nz = np.abs(ref) > 1e-250        # relative error is meaningless near underflow
    rel = float(np.max(d[nz] / np.abs(ref[nz]))) if nz.any() else 0.0
    return float(np.max(d)), rel


def measure_w1(n_ticks: int = W.N_TICKS, peers=None, repeats: int = 3,
               budget_s: float = 15.0, log=print) -> list[dict]:
    """Time and compare every W1 implementation over ``n_ticks`` ticks."""
    H.warmup()
    rows = []
    t_hand, ref = best_time(lambda: H.w1_hand_fused(n_ticks), repeats=50,
                            budget_s=2.0)
    rows.append(dict(impl="hand_fused", n_ticks=n_ticks, build_s=0.0,
                     run_s=t_hand, max_abs=0.0, max_rel=0.0))
    log(_fmt_row(rows[-1], t_hand))
    for name, fn in [("reference", H.w1_reference),
                     ("reference-closed-loop", H.w1_reference_closed_loop)]:
        t, y = best_time(lambda: fn(n_ticks), repeats=repeats, budget_s=budget_s)
        a, r = _diffs(y, ref)
        rows.append(dict(impl=name, n_ticks=n_ticks, build_s=0.0, run_s=t,
                         max_abs=a, max_rel=r))
        log(_fmt_row(rows[-1], t_hand))
    for name, prepare in W1_PEERS.items():
        if peers is not None and _base(name) not in peers:
            continue
        t0 = time.perf_counter()
        run = prepare()
        t_build = time.perf_counter() - t0
        t, y = best_time(lambda: run(n_ticks), repeats=repeats, budget_s=budget_s)
        a, r = _diffs(y, ref)
        rows.append(dict(impl=name, n_ticks=n_ticks, build_s=t_build, run_s=t,
                         max_abs=a, max_rel=r))
        log(_fmt_row(rows[-1], t_hand))
    return rows


def measure_w2(n_blocks: int, ticks: dict[str, dict[int, int | None]] = None,
               peers=None, repeats: int = 3, budget_s: float = 15.0,
               log=print) -> list[dict]:
    """Time and compare every W2 implementation for a chain of ``n_blocks``."""
    ticks = W2_TICKS if ticks is None else ticks
    H.warmup()
    rows = []
    n_hand = ticks["hand_fused"][n_blocks]
    t_hand, _ = best_time(lambda: H.w2_hand_fused(n_blocks, n_hand),
                          repeats=20, budget_s=3.0)
    per_hand = t_hand / (n_blocks * n_hand)
    rows.append(dict(impl="hand_fused", n_blocks=n_blocks, n_ticks=n_hand,
                     build_s=0.0, run_s=t_hand, per_block_tick_s=per_hand,
                     max_abs=0.0, max_rel=0.0, tap_abs=None))
    log(_fmt_row2(rows[-1], per_hand))

    n_ref = ticks["reference"][n_blocks]
    t, y = best_time(lambda: H.w2_reference(n_blocks, n_ref), repeats=repeats,
                     budget_s=budget_s)
    a, r = _diffs(y, H.w2_hand_fused(n_blocks, n_ref))
    rows.append(dict(impl="reference", n_blocks=n_blocks, n_ticks=n_ref,
                     build_s=0.0, run_s=t, per_block_tick_s=t / (n_blocks * n_ref),
                     max_abs=a, max_rel=r, tap_abs=None))
    log(_fmt_row2(rows[-1], per_hand))

    for name, prepare in W2_PEERS.items():
        if peers is not None and _base(name) not in peers:
            continue
        n = ticks.get(name, {}).get(n_blocks)
        if n is None:
            rows.append(dict(impl=name, n_blocks=n_blocks, skipped=SKIP_REASON.get(
                name, "skipped")))
            log(f"  {name:22s} N={n_blocks:<5d} skipped: {rows[-1]['skipped']}")
            continue
        t0 = time.perf_counter()
        run = prepare(n_blocks)
        t_build = time.perf_counter() - t0
        t, y = best_time(lambda: run(n), repeats=repeats, budget_s=budget_s)
        a, r = _diffs(y, H.w2_hand_fused(n_blocks, n))
        tap_abs = None
        if n_blocks > TAP + 1:
            y_tap = prepare(n_blocks, TAP)(n)
            tap_abs, _ = _diffs(y_tap, H.w2_hand_fused(TAP + 1, n))
        rows.append(dict(impl=name, n_blocks=n_blocks, n_ticks=n,
                         build_s=t_build, run_s=t,
                         per_block_tick_s=t / (n_blocks * n),
                         max_abs=a, max_rel=r, tap_abs=tap_abs,
                         last_max=float(np.max(np.abs(y)))))
        log(_fmt_row2(rows[-1], per_hand))
    return rows


def _base(name: str) -> str:
    return "python-control" if name.startswith("python-control") else name


def _fmt_row(row: dict, t_hand: float) -> str:
    return (f"  {row['impl']:22s} ticks={row['n_ticks']:<6d} "
            f"build {row['build_s']:8.3f} s  run {row['run_s']:10.6f} s  "
            f"x{row['run_s'] / t_hand:9.0f}  max|diff| {row['max_abs']:.2e}  "
            f"max rel {row['max_rel']:.2e}")


def _fmt_row2(row: dict, per_hand: float) -> str:
    tap = row.get("tap_abs")
    tap_s = f"  block{TAP} max|diff| {tap:.2e}" if tap is not None else ""
    last = row.get("last_max")
    last_s = f"  (max|y| {last:.1e})" if last is not None and last < 1e-3 else ""
    return (f"  {row['impl']:22s} N={row['n_blocks']:<5d} ticks={row['n_ticks']:<6d} "
            f"build {row['build_s']:7.3f} s  run {row['run_s']:9.5f} s  "
            f"{row['per_block_tick_s'] * 1e9:11.1f} ns/block-tick  "
            f"x{row['per_block_tick_s'] / per_hand:8.0f}  "
            f"max|diff| {row['max_abs']:.2e}  max rel {row['max_rel']:.2e}"
            f"{last_s}{tap_s}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="small sizes for a fast smoke check")
    ap.add_argument("--w1-ticks", type=int, default=None,
                    help=f"W1 ticks for every implementation (default {W.N_TICKS}, "
                         "--quick 1000)")
    ap.add_argument("--w2-blocks", type=int, nargs="*", default=list(W.W2_BLOCKS))
    ap.add_argument("--peers", nargs="*", default=None,
                    choices=["bdsim", "pathsim", "python-control"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--budget", type=float, default=15.0,
                    help="seconds after which a peer's repeats stop")
    ap.add_argument("--tol", type=float, default=1e-9,
                    help="agreement tolerance (max abs diff)")
    args = ap.parse_args(argv)

    w1_ticks = args.w1_ticks or (1000 if args.quick else W.N_TICKS)
    ticks = {k: dict(v) for k, v in
             (QUICK_W2_TICKS if args.quick else W2_TICKS).items()}
    t0 = time.perf_counter()
    H.warmup()
    print(f"hand-fused numba warm-up (compile or cache load): "
          f"{time.perf_counter() - t0:.2f} s")
    print(f"W1 closed-loop spectral radius {W.w1_spectral_radius():.6f}; gains "
          f"Kp={W.KP:g} Ki={W.KI:g} Kd={W.KD:g} Nf={W.NF:g}")
    print(f"\nW1 ({w1_ticks} ticks)")
    rows = measure_w1(w1_ticks, peers=args.peers, repeats=args.repeats,
                      budget_s=args.budget)
    for n_blocks in args.w2_blocks:
        print(f"\nW2 N={n_blocks}")
        for per_n in ticks.values():     # an N not in the table: use the largest N's
            per_n.setdefault(n_blocks, per_n[max(per_n)])
        rows += measure_w2(n_blocks, ticks=ticks, peers=args.peers,
                           repeats=args.repeats, budget_s=args.budget)

    bad = [r for r in rows if "skipped" not in r
           and max(r["max_abs"], r.get("tap_abs") or 0.0) > args.tol]
    print()
    if bad:
        for r in bad:
            print(f"DISAGREE: {r['impl']} {r.get('n_blocks', 'W1')} "
                  f"max|diff| {r['max_abs']:.3e}")
        return 1
    print(f"all implementations agree to {args.tol:g} (max abs diff)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
