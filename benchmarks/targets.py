"""Issue 17's targets against the last measurements: benchmarks/results/targets.md.

    python -m benchmarks.targets

Reads what ``benchmarks.run`` (engine.json), ``benchmarks.bench_step`` (step.json)
and ``benchmarks.bench_compile`` (compile.json) wrote, says per target whether it
holds and by how much it misses, and appends what was tried
(``TRIED``). Numbers are copied, never re-measured here.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .run import _assemble, _atomic

HERE = Path(__file__).resolve().parent

TRIED = [
    "Literal sizes: the table loop's source gets one branch per kind and slice-size signature "
    "(`compiler.Variant`: the sizes of x, u, p, y that the kind's kernels read (`.size`, `.shape`, `len`), up to "
    "16 values, as literals, at most 3 signatures per kind, the rest "
    "of a kind's blocks share a branch with sizes as data), so numba unrolls the kernels' loops; offsets stay "
    "data. A diagram that differs only in sizes a kernel never reads (a moving average's ring) or above 16 "
    "(recorded data, tables) reuses the loop; one that differs in a size a kernel reads (a port width) "
    "compiles its own, a few seconds for W1.",
    "Reciprocals: the PID stores 1 / (1 + Nf T) and the moving average 1 / n in their packed parameters and "
    "multiply per tick (the hand-fused loop does the same).",
    "Stack working copies in the specialized loop (`views.stack_array`): every block's state, its parameters "
    "up to 256 values (larger ones, such as `Playback` data, stay on the heap) and the signals and gather "
    "scratch are copied to the loop's stack frame at entry and back at the end or an early stop. A kernel that "
    "raises leaves the heap arrays as they were at the call's first tick; the simulator then replays the call "
    "in the table loop, which raises the same exception at the same tick and leaves the state as it always "
    "did. (A try/except in the generated loop was tried first: numba cannot re-raise, and the SSA pass "
    "recursed past Python's limit on the W1 loop.)",
    "set_param fast path: bound once per parameter name; a float, an int or a float64 array of the declared "
    "shape skips the conversion and broadcasting, keeps the NaN / declared-finite / packed-size checks, and "
    "calls `pack_params`; the PID's is plain Python arithmetic per channel (its numpy version cost ~45 us). "
    "Everything else, and every refused value, takes the full validation with its messages.",
    "Cold compile, profiled with numba's event hooks (bench_compile): in the cleft loop (23 blocks, 15 kinds) "
    "cold, `run_ticks`'s type inference (which includes compiling the kernels' callees such as `rls_update`), "
    "lowering, SSA reconstruction and the inlining pass dominated; the last two grow faster than linearly with "
    "the size of the loop function. So kernels of more than `codegen.INLINE_MAX` = 160 bytecode "
    "instructions are now called as their own `@njit(cache=True)` functions (compiled once, cached on disk and "
    "shared by every loop that uses them) instead of being inlined into every branch; small kernels, where a "
    "call would dominate, stay inlined (W1 and W2 are unchanged by this). Measured back to back on 2026-12-17: the "
    "cleft loop cold with every kernel inlined (`PALPATE_INLINE_MAX=100000`, the old behaviour) 35.0 s (load "
    "0.1) against 24.6 s with the large ones called (load 1.0); 32.1 s against 23.5 s at load 1.8, and 180 s "
    "against 81 s at load 4.9. A call costs little at run time: W1 with every kernel called "
    "(`PALPATE_INLINE_MAX=0`) ran 37 ns per tick against 32 ns with all of them inlined (load 0.6), under 1 ns "
    "per call; what a called kernel loses is the literal sizes. The run time of the paper's loops with their "
    "large kernels called was not measured against the inlined version. What is left of a cold paper loop is "
    "mostly compiling the large kernels themselves (type inference of `_tissue_output` ~4.5 s, "
    "`_impedance_estimator_update` ~4.3 s with `rls_update` and `rls_floor_check`), once per cache now that "
    "they are cached functions: the second and third paper loops in one cache compile in 10-11 s. Not tried for lack of time: compiling kinds in parallel processes, a warm-up "
    "command, making those kernels cheaper to type (their files are not the engine's).",
    "Of W1's remaining gap, part is `run()`'s own Python per call (two loop calls for the first-chunk "
    "timing, the log and Results objects; the available-memory read, ~20 us, is now skipped for logs under "
    "16 MiB) on a 0.12 ms workload: the compiled loop called directly for the 10,000 ticks, with the same log, "
    "was 2.59x (table) and 1.53x (specialized) the hand-fused loop on 2026-12-17 (load 1.0), against "
    "2.80x / 1.70x through `sim.reset(); sim.run(steps=10_000)`. The rest is in the kernels' general forms "
    "(the moving average's float-coded ring position and periodic exact re-summation, the PID's limits and "
    "anti-windup test, the log's indexed gather) and, in the table loop, the dispatch and the offset loads.",
    "Literal-size loops are capped: a process generates at most `codegen.SIZED_LOOPS_PER_KINDS` = 2 new ones "
    "per set of kinds, then gives further layouts of those kinds the loop with sizes as data (same values), so "
    "tests that sweep port widths do not compile a loop per width.",
]


def _load(name: str) -> dict | None:
    path = HERE / "results" / name
    return json.loads(path.read_text()) if path.exists() else None


def _verdict(value: float, target: float, unit: str = "x") -> str:
    shown = f"{value:.2f}{unit}" if unit == "x" else f"{value:.2f} {unit}"
    if value <= target:
        return f"met ({shown})"
    return f"missed ({shown}, {100 * (value / target - 1):.0f} % over)"


def main(argv=None) -> int:
    engine, step, comp = _load("engine.json"), _load("step.json"), _load("compile.json")
    lines = ["## Issue 17 targets: where they stand", ""]
    loads = []
    if engine and engine.get("load"):
        loads += engine["load"]
    if step:
        loads.append(step["load"])
    for r in (comp or {}).values():
        loads += [v.get("load", 0.0) for v in r.values() if isinstance(v, dict)]
    if loads and max(loads) > 1.2:
        lines += [f"Not a quiet machine: the 1-minute load was {min(loads):.1f}-{max(loads):.1f} on 2 cores while these "
                  "were measured (other engineers' jobs, and the engine tests), so times are longer and ratios "
                  "noisier than on an idle machine; none of them is presented as a quiet-machine figure.", ""]
    if engine:
        load = engine.get("load")
        when = f" (1-minute load {load[0]:.2f} / {load[1]:.2f} during the timings)" if load else ""
        w1 = engine["w1"]
        lines += [f"From `benchmarks.run`{when}:", "",
                  f"- W1 table loop <= 2.5x hand-fused: {_verdict(w1['ratio'], 2.5)}.",
                  f"- W1 specialized loop <= 1.3x: {_verdict(w1['specialized_ratio'], 1.3)}."]
        for r in engine["w2"]:
            lines.append(f"- W2 N = {r['n_blocks']}, table loop <= 2x: {_verdict(r['ratio'], 2.0)} "
                         f"({r['palpate_ns']:.2f} ns per block-tick).")
        for r in engine["w2"]:
            if "specialized_ratio" in r:
                lines.append(f"- W2 N = {r['n_blocks']}, specialized loop <= 2x: {_verdict(r['specialized_ratio'], 2.0)} "
                             f"({r['specialized_ns']:.2f} ns per block-tick).")
            else:
                lines.append(f"- W2 N = {r['n_blocks']}, specialized loop: not specialized (more than "
                             "SPECIALIZE_MAX_BLOCKS = 48 blocks; `specialize=True` runs the table loop, see W2).")
        for r in engine.get("dss_chain", []):
            lines.append(f"- 1x1 DiscreteStateSpace chain N = {r['n_blocks']} within 1.5x of FirstOrderLowPass: "
                         f"{_verdict(r['ratio'], 1.5)} ({r['dss_ns']:.2f} against {r['lowpass_ns']:.2f} ns).")
        c = w1["compile"]
        lines.append(f"- W1 compile (run.py's own fresh-process measurement): cold {c['cold']['compile_s']:.2f} s "
                     f"(<= 3 s: {_verdict(c['cold']['compile_s'], 3.0, 's')}), cached "
                     f"{c['cached']['compile_s']:.2f} s (<= 1 s: {_verdict(c['cached']['compile_s'], 1.0, 's')}).")
        lines.append("")
    if step:
        rows = step["rows"]
        med, p99 = rows["sim.step(ref=0.01)"]
        fast = next(v for k, v in rows.items() if k.startswith("sim.set_param('pid.kp', 150.0)"))
        lines += [f"From `benchmarks.bench_step` (1-minute load {step['load']:.2f}):", "",
                  f"- step() median <= 5 us: {_verdict(med, 5.0, 'us')}; p99 <= 20 us: {_verdict(p99, 20.0, 'us')}.",
                  f"- set_param fast path median <= 10 us: {_verdict(fast[0], 10.0, 'us')}.", ""]
    if comp:
        lines += ["From `benchmarks.bench_compile` (load per row in its table):", ""]
        for which, r in comp.items():
            if which == "sequence":
                seq = ", then ".join(f"{w} {v['compile_s']:.1f} s" for w, v in r.items() if "compile_s" in v)
                lines.append(f"- the paper's loops one after the other in one fresh cache: {seq}.")
                continue
            cold, cached = r.get("cold", {}), r.get("cached", {})
            if "compile_s" not in cold or "compile_s" not in cached:
                lines.append(f"- {which}: failed to measure.")
                continue
            target = 3.0 if which.startswith("w1") else 20.0
            lines.append(f"- {which}: cold {_verdict(cold['compile_s'], target, 's')} against {target:g} s "
                         f"(load {cold['load']:.1f}); cached {_verdict(cached['compile_s'], 1.0, 's')} against 1 s.")
        lines.append("")
    lines += ["Not measured here: the cold test suite (<= 10 min) and `palpate reproduce --quick` (<= 3 min).", "",
              "What was built and tried:", ""]
    lines += [f"- {t}" for t in TRIED]
    lines.append("")
    _atomic(HERE / "results" / "targets.md", "\n".join(lines))
    _assemble(HERE / "RESULTS.md")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
