"""Run the engine benchmarks W1 and W2 and write benchmarks/RESULTS.md.

    python -m benchmarks.run [--quick] [--no-peers]

Every number is measured in this run: palpate's compiled diagram against the
hand-fused @njit loop of the same computation and against the peers (bdsim,
PathSim, python-control) where they are installed (`pip install -e ".[bench]"`).
Compile times are measured in fresh processes: cold (empty cache folder) and
again from the disk cache.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from palpate.diagrams.codegen import SEGMENT_BLOCKS
from palpate.diagrams.runtime import SPECIALIZE_MAX_BLOCKS

from . import hand_fused as H
from .agreement import exit_code
from . import workloads as W
from .palpate_workloads import dss_chain_diagram, w1_diagram, w1_generic_diagram, w2_diagram

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

_COMPILE_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
from benchmarks.palpate_workloads import w1_diagram, w2_diagram
t_import = time.perf_counter() - t0
which, n = sys.argv[1], int(sys.argv[2])
d = w1_diagram() if which.startswith("w1") else w2_diagram(n)[0]
t0 = time.perf_counter()
sim = d.compile(log=None, specialize=which == "w1-specialized")
print(json.dumps({"import_s": t_import, "compile_s": time.perf_counter() - t0}))
"""


def compile_times(which: str, n: int = 0) -> dict:
    """Compile time in a new process, cold (fresh cache folder) then from that disk cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, PALPATE_CACHE_DIR=cache, NUMBA_CACHE_DIR=os.path.join(cache, "numba"))
        out = {}
        for label in ("cold", "cached"):
            proc = subprocess.run([sys.executable, "-c", _COMPILE_SCRIPT, which, str(n)], cwd=ROOT, env=env,
                                  capture_output=True, text=True, check=True)
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
        return out


def best_of(fn, repeats: int, budget_s: float = 5.0) -> float:
    best, spent = np.inf, 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        best, spent = min(best, dt), spent + dt
        if spent > budget_s:
            break
    return best


ROUNDS = 3
CHECK_ROUNDS = 10
"""Rounds (each the best of 30 runs, with and without ``check_finite``) for the cost of W1's finite check."""
"""Every timing is the best of this many rounds, the implementations of one table interleaved in each."""


def _runner(sim, n_ticks: int, signal: str, **run_options):
    def once():
        sim.reset()
        return sim.run(steps=n_ticks, **run_options)

    return once, lambda: once()[signal][:, 0]


def palpate_w1(n_ticks: int, specialize: bool = False, **run_options):
    """(timed call, trajectory) of W1 compiled as the table loop or specialized (``run_options`` for ``run``)."""
    return _runner(w1_diagram().compile(log=["plant.y"], specialize=specialize), n_ticks, "plant.y", **run_options)


def palpate_w1_generic(n_ticks: int, specialize: bool = False):
    """(timed call, trajectory) of W1-generic (DiscreteTransferFunction PID, DiscreteStateSpace plant)."""
    return _runner(w1_generic_diagram().compile(log=["plant.y"], specialize=specialize), n_ticks, "plant.y")


def palpate_chain(diagram_and_last, n_ticks: int, specialize: bool = False):
    d, last = diagram_and_last
    return _runner(d.compile(log=[last], specialize=specialize), n_ticks, last)


def rounds(calls: dict, repeats: int) -> dict:
    """Best time per named call over :data:`ROUNDS` interleaved rounds of ``best_of(call, repeats)``."""
    best = {name: np.inf for name in calls}
    for _ in range(ROUNDS):
        for name, call in calls.items():
            best[name] = min(best[name], best_of(call, repeats))
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer ticks for the slow peers, skip N=1000 peers")
    ap.add_argument("--no-peers", action="store_true", help="palpate and the hand-fused loop only")
    ap.add_argument("--out", type=Path, default=HERE / "RESULTS.md")
    args = ap.parse_args(argv)

    H.warmup()
    lines = []
    report = {}

    # ---- W1
    n = W.N_TICKS
    load_start = os.getloadavg()[0]
    table_sim = w1_diagram().compile(log=["plant.y"])
    table_once, table_y = _runner(table_sim, n, "plant.y")
    spec_once, spec_y = palpate_w1(n, specialize=True)
    unchecked_once, _ = _runner(table_sim, n, "plant.y", check_finite=False)
    best = rounds({"hand": lambda: H.w1_hand_fused(n), "table": table_once, "spec": spec_once,
                   "unchecked": unchecked_once}, 15)
    t_hand, t_pal, t_spec, t_unchecked = best["hand"], best["table"], best["spec"], best["unchecked"]
    # the check's cost is a few us in 0.5 ms: on one simulator, in more rounds than the table's
    check = {name: np.inf for name in ("table", "unchecked")}
    for _ in range(CHECK_ROUNDS):
        for name, fn in (("table", table_once), ("unchecked", unchecked_once)):
            check[name] = min(check[name], best_of(fn, 30))
    ref = H.w1_hand_fused(n)
    y_pal, y_spec = table_y(), spec_y()
    w1_compile = compile_times("w1")
    w1_spec_compile = compile_times("w1-specialized")
    report["w1"] = dict(hand_s=t_hand, palpate_s=t_pal, ratio=t_pal / t_hand, specialized_s=t_spec,
                        specialized_ratio=t_spec / t_hand, unchecked_s=t_unchecked,
                        check_finite_cost=check["table"] / check["unchecked"] - 1, max_abs_diff=float(np.max(np.abs(y_pal - ref))),
                        specialized_max_abs_diff=float(np.max(np.abs(y_spec - ref))),
                        compile=w1_compile, specialized_compile=w1_spec_compile)
    print(f"W1 hand-fused {1e3 * t_hand:.3f} ms, palpate {1e3 * t_pal:.3f} ms (x{t_pal / t_hand:.2f}), "
          f"specialized {1e3 * t_spec:.3f} ms (x{t_spec / t_hand:.2f}), "
          f"compile cold {w1_compile['cold']['compile_s']:.2f} s / {w1_spec_compile['cold']['compile_s']:.2f} s, "
          f"cached {w1_compile['cached']['compile_s']:.2f} s / {w1_spec_compile['cached']['compile_s']:.2f} s")
    gen_table_once, gen_table_y = palpate_w1_generic(n)
    gen_spec_once, gen_spec_y = palpate_w1_generic(n, specialize=True)
    best = rounds({"hand": lambda: H.w1_generic_hand_fused(n), "table": gen_table_once, "spec": gen_spec_once}, 15)
    ref_generic = H.w1_generic_hand_fused(n)
    report["w1_generic"] = dict(hand_s=best["hand"], palpate_s=best["table"], ratio=best["table"] / best["hand"],
                                specialized_s=best["spec"], specialized_ratio=best["spec"] / best["hand"],
                                max_abs_diff=float(np.max(np.abs(gen_table_y() - ref_generic))),
                                specialized_max_abs_diff=float(np.max(np.abs(gen_spec_y() - ref_generic))))
    generic = report["w1_generic"]
    print(f"W1-generic hand-fused {1e3 * generic['hand_s']:.3f} ms, palpate {1e3 * generic['palpate_s']:.3f} ms "
          f"(x{generic['ratio']:.2f}), specialized {1e3 * generic['specialized_s']:.3f} ms (x{generic['specialized_ratio']:.2f})")
    peers_w1 = []
    if not args.no_peers:
        from .check_peers import measure_w1

        peers_w1 = [r for r in measure_w1(n, repeats=2, budget_s=20.0)
                    if r["impl"] not in ("hand_fused", "reference", "reference-closed-loop")]

    # ---- W2, and the same chain of 1x1 DiscreteStateSpace blocks
    w2 = []
    dss = []
    for nb in W.W2_BLOCKS:
        ref2 = H.w2_hand_fused(nb, n)
        lp_once, lp_y = palpate_chain(w2_diagram(nb), n)
        ss_once, ss_y = palpate_chain(dss_chain_diagram(nb), n)
        calls = {"hand": lambda: H.w2_hand_fused(nb, n), "lp": lp_once, "ss": ss_once}
        specialized = nb + 1 <= SPECIALIZE_MAX_BLOCKS  # the Sine source is a block too (no limit since issue 28)
        if specialized:
            sp_once, sp_y = palpate_chain(w2_diagram(nb), n, specialize=True)
            calls["sp"] = sp_once
        best = rounds(calls, 7)
        t_h, t_p, t_s = best["hand"], best["lp"], best["ss"]
        row = dict(n_blocks=nb, hand_ns=1e9 * t_h / (nb * n), palpate_ns=1e9 * t_p / (nb * n),
                   max_abs_diff=float(np.max(np.abs(lp_y() - ref2))))
        row["ratio"] = row["palpate_ns"] / row["hand_ns"]
        if specialized:
            row.update(specialized_ns=1e9 * best["sp"] / (nb * n), specialized_ratio=best["sp"] / t_h,
                       specialized_max_abs_diff=float(np.max(np.abs(sp_y() - ref2))))
        w2.append(row)
        dss.append(dict(n_blocks=nb, lowpass_ns=row["palpate_ns"], dss_ns=1e9 * t_s / (nb * n),
                        ratio=t_s / t_p, max_abs_diff=float(np.max(np.abs(ss_y() - ref2)))))
        print(f"W2 N={nb}: hand {row['hand_ns']:.2f} ns/block-tick, palpate {row['palpate_ns']:.2f} (x{row['ratio']:.2f}), "
              f"max|diff| {row['max_abs_diff']:.1e}; DiscreteStateSpace chain {dss[-1]['dss_ns']:.2f} ns/block-tick "
              f"(x{dss[-1]['ratio']:.2f} the low-pass chain), max|diff| {dss[-1]['max_abs_diff']:.1e}")
    load_end = os.getloadavg()[0]
    w2_compile = compile_times("w2", 1000)
    print(f"W2 N=1000 compile cold {w2_compile['cold']['compile_s']:.2f} s, cached {w2_compile['cached']['compile_s']:.2f} s")
    peers_w2 = []
    if not args.no_peers:
        from .check_peers import W2_TICKS, measure_w2

        ticks = W2_TICKS
        for nb in W.W2_BLOCKS:
            if args.quick and nb == 1000:
                continue
            peers_w2 += [r for r in measure_w2(nb, ticks=ticks, repeats=1, budget_s=20.0)
                         if r["impl"] not in ("hand_fused", "reference")]

    # ---- report
    lines += [
        "# Benchmarks",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} on {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}; `python -m benchmarks.run"
        f"{' --quick' if args.quick else ''}{' --no-peers' if args.no_peers else ''}`. All numbers of one table come from one run; each time is the "
        f"best of {ROUNDS} rounds that interleave the implementations compared. 1-minute load "
        f"{load_start:.2f} at the start of the timings and {load_end:.2f} at their end"
        f"{' (other jobs were running: the absolute times and ratios are noisier than on an idle machine)' if max(load_start, load_end) > 1.2 else ' (quiet)'}.",
        "",
        "## W1: PID loop on a mass-spring-damper with a 40-tap moving average, 10,000 ticks at 1 kHz",
        "",
        "| implementation | run [ms] | x hand-fused | max abs diff to hand-fused |",
        "|---|---:|---:|---:|",
        f"| hand-fused @njit | {1e3 * t_hand:.3f} | 1.00 | 0 |",
        f"| **palpate**, shared table loop (default) | {1e3 * t_pal:.3f} | {t_pal / t_hand:.2f} | {report['w1']['max_abs_diff']:.1e} |",
        f"| **palpate**, `compile(specialize=True)` | {1e3 * t_spec:.3f} | {t_spec / t_hand:.2f} | "
        f"{report['w1']['specialized_max_abs_diff']:.1e} |",
        f"| palpate, table loop, `run(check_finite=False)` | {1e3 * t_unchecked:.3f} | {t_unchecked / t_hand:.2f} | "
        f"{report['w1']['max_abs_diff']:.1e} |",
    ]
    for r in peers_w1:
        scale = n / r["n_ticks"]
        lines.append(f"| {r['impl']} | {1e3 * r['run_s'] * scale:.1f} | {r['run_s'] * scale / t_hand:.0f} | {r['max_abs']:.1e} |")
    c, cs = report["w1"]["compile"], report["w1"]["specialized_compile"]
    cost = report["w1"]["check_finite_cost"]
    lines += [
        "",
        f"`run()` checks by default that every value stayed finite (issue 24; a chunk of ticks checked at its end, "
        f"replayed at every tick only if something went non-finite): it costs W1 {100 * cost:.1f} % "
        f"(target at most 5 %, {'met' if cost <= 0.05 else 'missed'}), measured on one simulator with and "
        f"without the check in {CHECK_ROUNDS} interleaved rounds of best-of-30 (the table's two rows are "
        "two samples of the W1 rounds, noisier by a few percent).",
        "",
        "Peers run the same equations; their rows are scaled to 10,000 ticks when timed on fewer."
        if peers_w1 else "Peers not run (`--no-peers`); their last figures are in this file's git history.",
        "",
        f"palpate compile in a new process (targets: cold <= 3 s, from the disk cache <= 1 s): table loop "
        f"cold {c['cold']['compile_s']:.2f} s, cached {c['cached']['compile_s']:.2f} s; specialized cold "
        f"{cs['cold']['compile_s']:.2f} s, cached {cs['cached']['compile_s']:.2f} s; import {c['cached']['import_s']:.2f} s.",
        f"Targets (issue 17): the table loop at most 2.5x hand-fused, {_verdict(t_pal / t_hand, 2.5)}; the specialized "
        f"loop at most 1.3x, {_verdict(t_spec / t_hand, 1.3)}. The table loop writes each block's small slice sizes "
        "(those of x, u, p, y that a kernel reads, up to 16 values) into its source per kind, so the kernels' "
        "loops unroll; offsets stay data, so "
        "one compile still serves every diagram of the same kinds and sizes. The specialized loop also bakes the "
        "offsets in and works on copies of every block's state and parameters and of the signals on its own "
        "stack, copied in at entry and back at exit, so LLVM sees that nothing aliases. What remains against the "
        "hand-fused loop: the moving average's ring (the hand-fused loop keeps a running sum in a register), "
        "the PID's and the state-space block's general forms (limits, derivative filter flag, matrix loops), "
        "the log, and the table loop's dispatch and loads of offsets.",
        "",
        "## W1-generic: W1 from the generic LTI blocks, 10,000 ticks at 1 kHz",
        "",
        "The PID as a `DiscreteTransferFunction` second order in z^-1, the plant as a 2-state "
        "`DiscreteStateSpace` (`benchmarks.workloads`), against a hand-fused loop of the same recursions, timed in "
        "the same process in interleaved rounds.",
        "",
        "| implementation | run [ms] | x hand-fused | max abs diff to hand-fused |",
        "|---|---:|---:|---:|",
        f"| hand-fused @njit | {1e3 * generic['hand_s']:.3f} | 1.00 | 0 |",
        f"| **palpate**, shared table loop (default) | {1e3 * generic['palpate_s']:.3f} | {generic['ratio']:.2f} | "
        f"{generic['max_abs_diff']:.1e} |",
        f"| **palpate**, `compile(specialize=True)` | {1e3 * generic['specialized_s']:.3f} | {generic['specialized_ratio']:.2f} | "
        f"{generic['specialized_max_abs_diff']:.1e} |",
        "",
        f"Targets (issue 28): the table loop at most 2.5x hand-fused, {_verdict(generic['ratio'], 2.5)}; the specialized "
        f"loop at most 1.3x, {_verdict(generic['specialized_ratio'], 1.3)}.",
        "",
        "## W2: a chain of N first-order low-pass blocks, 10,000 ticks",
        "",
        "| N | hand-fused [ns/block-tick] | palpate [ns/block-tick] | x hand-fused | max abs diff | "
        "specialized [ns/block-tick] | x hand-fused |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in w2:
        spec = (f"{r['specialized_ns']:.2f} | {r['specialized_ratio']:.2f}" if "specialized_ns" in r
                else "— (table loop) | —")
        lines.append(f"| {r['n_blocks']} | {r['hand_ns']:.2f} | {r['palpate_ns']:.2f} | {r['ratio']:.2f} | "
                     f"{r['max_abs_diff']:.1e} | {spec} |")
    lines += [
        "",
        f"palpate compile for N = 1000 in a new process: cold {w2_compile['cold']['compile_s']:.2f} s (target <= 10 s), "
        f"cached {w2_compile['cached']['compile_s']:.2f} s.",
        "",
        "Target: per block-tick cost flat in N and within 2x the hand-fused loop (table loop). "
        + "; ".join(f"N = {r['n_blocks']}: {_verdict(r['ratio'])}" for r in w2) + ". "
        "At N = 10 the fixed cost of a tick (the Sine source's kernel, the log) is shared among few blocks, "
        "while the hand-fused loop keeps the whole chain in registers. The specialized loop is one function "
        f"up to {SEGMENT_BLOCKS} blocks and above that a sequence of compiled segments of at most "
        f"{SEGMENT_BLOCKS} blocks over one stack array (`palpate.diagrams.codegen.SEGMENT_BLOCKS`; "
        "benchmarks/results/large_specialized.md), so every N is specialized. Target (specialized): "
        + "; ".join(f"N = {r['n_blocks']}: {_verdict(r['specialized_ratio'])}" for r in w2 if "specialized_ns" in r)
        + ".",
        "",
        "## The same chain of 1x1 `DiscreteStateSpace` blocks (A = 1 - alpha, B = alpha, C = 1 - alpha, D = alpha)",
        "",
        "| N | FirstOrderLowPass chain [ns/block-tick] | DiscreteStateSpace chain [ns/block-tick] | x low-pass | "
        "max abs diff to hand-fused W2 |",
        "|---:|---:|---:|---:|---:|",
        *[f"| {r['n_blocks']} | {r['lowpass_ns']:.2f} | {r['dss_ns']:.2f} | {r['ratio']:.2f} | {r['max_abs_diff']:.1e} |"
          for r in dss],
        "",
        "Target: within 1.5x the low-pass chain; "
        + "; ".join(f"N = {r['n_blocks']}: {_verdict(r['ratio'], 1.5)}" for r in dss) + ".",
        "",
    ]
    if peers_w2:
        lines += ["Peers on W2 (slow peers timed on fewer ticks; per block-tick cost):", "",
                  "| peer | N | ticks | ns/block-tick | x hand-fused | max abs diff |", "|---|---:|---:|---:|---:|---:|"]
        hand_by_n = {r["n_blocks"]: r["hand_ns"] for r in w2}
        for r in peers_w2:
            if "skipped" in r:
                lines.append(f"| {r['impl']} | {r['n_blocks']} | - | skipped: {r['skipped']} | | |")
                continue
            ns = 1e9 * r["per_block_tick_s"]
            lines.append(f"| {r['impl']} | {r['n_blocks']} | {r['n_ticks']} | {ns:.0f} | {ns / hand_by_n[r['n_blocks']]:.0f} | {r['max_abs']:.1e} |")
        lines.append("")
    text = "\n".join(lines) + "\n"
    section = HERE / "results" / "engine.md"
    section.parent.mkdir(exist_ok=True)
    _atomic(section, text)
    _assemble(args.out)
    _atomic(HERE / "results" / "engine.json", json.dumps(dict(report, w2=w2, dss_chain=dss, w2_compile=w2_compile,
                                                               load=[load_start, load_end]), indent=2))
    print(f"wrote {section} and {args.out}")
    checked = [("W1 table loop", report["w1"]["max_abs_diff"]),
               ("W1 specialized loop", report["w1"]["specialized_max_abs_diff"]),
               ("W1-generic table loop", report["w1_generic"]["max_abs_diff"]),
               ("W1-generic specialized loop", report["w1_generic"]["specialized_max_abs_diff"])]
    checked += [(f"W2 N={r['n_blocks']}", r["max_abs_diff"]) for r in w2]
    checked += [(f"W2 N={r['n_blocks']} specialized", r["specialized_max_abs_diff"]) for r in w2
                if "specialized_max_abs_diff" in r]
    checked += [(f"DiscreteStateSpace chain N={r['n_blocks']}", r["max_abs_diff"]) for r in dss]
    checked += [(f"peer {r['impl']} (W1)", r["max_abs"]) for r in peers_w1]
    checked += [(f"peer {r['impl']} (W2 N={r['n_blocks']})", r["max_abs"]) for r in peers_w2 if "max_abs" in r]
    return exit_code(checked)


def _verdict(ratio: float, target: float = 2.0) -> str:
    if ratio <= target:
        return f"meets it ({ratio:.2f}x)"
    return f"misses it ({ratio:.2f}x, {100 * (ratio / target - 1):.0f} % over)"


def _atomic(path: Path, text: str) -> None:
    from palpate.diagrams.io import write_text_atomically

    write_text_atomically(path, text)


def _assemble(out: Path) -> None:
    """RESULTS.md: every section in benchmarks/results/*.md, engine first."""
    parts = sorted((HERE / "results").glob("*.md"), key=lambda p: (p.stem != "engine", p.stem))
    _atomic(out, "\n".join(p.read_text() for p in parts))


if __name__ == "__main__":
    sys.exit(main())
