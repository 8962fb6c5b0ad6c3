"""Large specialized loops (issue 28): compile time and per-tick time at 200 and 1,000 blocks, against the table loop.

    python -m benchmarks.large_specialized [--blocks 200 1000] [--rounds 7]

Each size runs in a new process with fresh ``PALPATE_CACHE_DIR`` and ``NUMBA_CACHE_DIR``
(a cold compile: the kernels and the loops). The diagram is a chain of cheap blocks, a
Sine then low-pass, gain, sum and slow-delay (rate 3) blocks in turn, with a UnitDelay
feeding the last block back to the first sum (a late update). In that process:
``compile(specialize=True)`` (segmented above ``codegen.SEGMENT_BLOCKS``) and then
``compile()`` are timed, with the part numba held its LLVM lock; then both loops run the
same ticks in interleaved rounds (``run(log=None, check_finite=False)``), and the median
per-tick time of each is kept; their states must end bit-identical.
Writes benchmarks/results/large_specialized.md, with ``uptime`` before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

_SCRIPT = r"""
import json, sys, time
import numpy as np
from numba.core import event
from palpate.blocks import FirstOrderLowPass, Gain, Sine, Sum, UnitDelay
from palpate.diagrams import Diagram
from palpate.diagrams.codegen import SEGMENT_BLOCKS


class Lock(event.Listener):
    def __init__(self):
        self.total, self.open = 0.0, []

    def on_start(self, ev):
        self.open.append(time.perf_counter())

    def on_end(self, ev):
        self.total += time.perf_counter() - self.open.pop()


lock = Lock()
event.register("numba:llvm_lock", lock)


def chain(n):
    d = Diagram(dt=1e-3)
    d.add("src", Sine(amplitude=1.0, frequency=3.0))
    d.add("fb", UnitDelay())
    prev = "src.y"
    for i in range(n - 2):
        block = (FirstOrderLowPass(cutoff=20.0 + i % 5), Gain(0.97), Sum("+-"), UnitDelay(rate=3, offset=i % 3))[i % 4]
        d.add(f"b{i}", block)
        if isinstance(block, Sum):
            d.connect(prev, f"b{i}.u1")
            d.connect("fb.y" if i == 2 else "src.y", f"b{i}.u2")
        else:
            d.connect(prev, f"b{i}.u")
        prev = f"b{i}.y"
    d.connect(prev, "fb.u")
    return d


n, rounds = int(sys.argv[1]), int(sys.argv[2])
out = {"blocks": n, "segment_blocks": SEGMENT_BLOCKS}
for label, specialize in (("specialized", True), ("table", False)):
    before = lock.total
    t0 = time.perf_counter()
    sim = chain(n).compile(log=None, specialize=specialize, progress=False)
    out[f"{label}_compile_s"] = time.perf_counter() - t0
    out[f"{label}_llvm_s"] = lock.total - before
    out[label] = sim
special, table = out.pop("specialized"), out.pop("table")
assert special.specialized and not table.specialized
ticks = max(1000, 40_000_000 // n)
times = {"specialized": [], "table": []}
for _ in range(rounds):
    for label, sim in (("table", table), ("specialized", special)):
        t0 = time.perf_counter()
        sim.run(steps=ticks, log=None, check_finite=False)
        times[label].append((time.perf_counter() - t0) / ticks)
out["ticks_per_round"] = ticks
out["rounds"] = rounds
for label, ts in times.items():
    out[f"{label}_tick_us"] = float(np.median(ts)) * 1e6
    out[f"{label}_tick_us_all"] = [t * 1e6 for t in ts]
out["bit_identical"] = bool(np.array_equal(special.X, table.X) and np.array_equal(special.S, table.S))
out["segments"] = sum(1 for name in special._loop.py_func.__globals__ if name.startswith(("outputs_", "late_")))
print(json.dumps(out))
"""

DIAGNOSIS = """\
### What was wrong (diagnosed 2026-12-22, numba 0.68.1, on this shared 2-core machine)

- **The 64-100-block loop never compiled.** With the guard lifted, `compile(specialize=True)` of a 64-block
  low-pass chain "ran" at 2 s per tick; per call it cost 8-11 s whatever the number of ticks (1, 3, 10), and
  `sim._loop.signatures` stayed empty. Calling the specialized loop directly raised `RecursionError` in numba's
  SSA reconstruction (`numba/core/ssa.py`, `_find_def_from_top` / `_find_def_from_bottom`, one pair of frames per
  dominator-tree level). The simulator's replay, meant for a kernel's exception inside the stack copies,
  caught it and re-ran every call in the table loop, after a failed compile attempt each time. The
  "0.2-0.45 s per tick" was that compile attempt divided among the ticks of a run.
- **Why SSA recursed:** the generated source copied each block's state and parameters with its own
  `for j in range(n)` loop, reusing the names `j`, `x`, `u`, `p` for every block. numba's IR of the loop
  (before inlining) had 206 / 398 / 590 / 782 blocks at 16 / 32 / 48 / 64 diagram blocks, a dominator tree
  101 / 197 / 293 / 389 levels deep (about 6 per diagram block), and `j` defined 65 / 129 / 193 / 257 times;
  a use of `j` in the copy-back loops walked the whole chain, past Python's recursion limit from about
  60 blocks.
- **Why compiles were slow even where they worked:** numba-level inlining of every kernel
  (`inline="always"`) and LLVM's SROA over numba's allocas, both growing faster than the number of blocks.
  At 48 blocks the old loop compiled in 40 s (LLVM 15.8 s, of it SROA 6.8 s; numba's `inline_inlinables`
  6.3 s). With the copy loops fixed: 29.7 s (SROA 8.7 s; the views hoisted out of the tick loop were live across
  the whole body); with the kernels called instead of inlined by numba (each compiled once per kind; LLVM
  inlines them): 10.9 s (SROA 4.1 s); with the views as call arguments too: 5.1 s (SROA 0.35 s). In one
  function SROA still grows about as n^2 (6.7 s at 200 blocks; 28 s compile), and with numba inlining the
  200-block loop took 238 s (`inline_inlinables` 54 s), so loops of more than 48 blocks are split into
  segments.
- **Why segments share one working array:** with the signals, state and parameters as separate stack arrays
  passed to a segment, LLVM could not tell them apart inside it and reloaded every value: segments LLVM did not
  inline back into the loop (48 blocks) ran 1.5 us per tick at 200 blocks against 0.63-1.04 us for those it did
  (16 blocks). With one array `w_` (signals, gather scratch, state, small parameters at constant offsets) every
  segment size ran alike (0.97 us at 48 and at 100 blocks a segment).

Fix (diagrams/codegen.py, `generate_specialized_source`; diagrams/runtime.py): no per-block copy loops
(straight-line copies, unique names), views as call arguments; above 48 blocks one stack array, kernels
called, segments of at most `SEGMENT_BLOCKS` = 48 blocks (each
a compiled function returning the code of its last block to ask to stop; the loop keeps the maximum, so the
last block to stop in a tick is named as before), and a loop that fails to compile now raises instead of
being replayed. No fallback: `SPECIALIZE_MAX_BLOCKS` is now unlimited.

Diagrams of at most 48 blocks keep one function with per-block stack arrays and numba-inlined small kernels
(called, LLVM left PID's and MovingAverage's updates as calls and W1 specialized ran 40-43 ns a tick instead of
24-25; with one working array for all it ran 25-27 ns instead of 22-23). Measured once against the code before
issue 28, alternating processes, load 1.6-2.0: W1 specialized 22.5-23.6 vs 22.4-22.5 ns a tick; the palpation
loop (20 blocks, specialized) cold compile 30.7 vs 32.6 s, 1,133 vs 1,161 ns a tick, state bit-identical.
"""


def measure(n: int, rounds: int) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, PALPATE_CACHE_DIR=cache, NUMBA_CACHE_DIR=os.path.join(cache, "numba"))
        load = os.getloadavg()[0]
        proc = subprocess.run([sys.executable, "-c", _SCRIPT, str(n), str(rounds)], cwd=ROOT, env=env,
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return {"blocks": n, "error": (proc.stderr.strip().splitlines() or ["failed"])[-1], "load": load}
        return dict(json.loads(proc.stdout.strip().splitlines()[-1]), load=load)


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load average: " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blocks", nargs="*", type=int, default=[200, 1000])
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    before = _uptime()
    rows = []
    for n in args.blocks:
        rows.append(measure(n, args.rounds))
        print(json.dumps(rows[-1]), flush=True)
    after = _uptime()
    lines = [
        "## Large specialized loops: compile and tick time against the table loop",
        "",
        f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} by `python -m benchmarks.large_specialized` "
        f"on {os.cpu_count()} cores **shared with other engineers' jobs** (compiles and tests ran alongside), so the "
        "times are longer and noisier than on an idle machine; the ratios come from interleaved rounds in one process.",
        f"`uptime` before: `{before}`; after: `{after}`.",
        "",
        "Chain of cheap blocks (Sine, then low-pass, gain, sum and rate-3 delay blocks in turn, a UnitDelay feeding "
        "the last block back: a late update). Cold compile in a fresh process and fresh caches, specialized first. "
        f"Per tick: median of {args.rounds} interleaved rounds of `run(log=None, check_finite=False)`.",
        "",
        "| blocks | segments | specialized compile [s] (LLVM) | table compile [s] (LLVM) | specialized tick [us] "
        "| table tick [us] | table / specialized | bit-identical | load at start |",
        "|---:|---:|---:|---:|---:|---:|---:|:---:|---:|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['blocks']} | failed: {r['error']} | | | | | | | {r['load']:.2f} |")
            continue
        lines.append(
            f"| {r['blocks']} | {r['segments']} | {r['specialized_compile_s']:.1f} ({r['specialized_llvm_s']:.1f}) "
            f"| {r['table_compile_s']:.1f} ({r['table_llvm_s']:.1f}) | {r['specialized_tick_us']:.3f} "
            f"| {r['table_tick_us']:.3f} | {r['table_tick_us'] / r['specialized_tick_us']:.2f}x "
            f"| {'yes' if r['bit_identical'] else 'NO'} | {r['load']:.2f} |")
    ok = [r for r in rows if "error" not in r]
    gate200 = [r for r in ok if r["blocks"] == 200]
    lines += [
        "",
        "Gates (issue 28): at 200 blocks compiled in at most 60 s: "
        + (f"{'met' if gate200[0]['specialized_compile_s'] <= 60 else 'missed'} "
           f"({gate200[0]['specialized_compile_s']:.1f} s)" if gate200 else "not measured")
        + "; faster than the table loop at every size: "
        + ("met" if ok and all(r["specialized_tick_us"] < r["table_tick_us"] for r in ok) else "missed")
        + "; no fallback (`SPECIALIZE_MAX_BLOCKS` unlimited).",
        "",
        DIAGNOSIS,
    ]
    out = HERE / "results" / "large_specialized.md"
    out.write_text("\n".join(lines))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
