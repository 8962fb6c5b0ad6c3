"""The exported C loop (``palpate.diagrams.export.export_c``) timed from C, beside the same loop in Python.

    python -m benchmarks.bench_export_c [--ticks N]

For W1 (``benchmarks.workloads``; its reference an exported input, the plant position
the output) with the table loop and with ``specialize=True``, and the README loop
(no inputs), per tick:

- "C step": ``name_step`` called once per tick from a C program (``cc -O2``), the
  inputs copied in and the outputs out each tick: the deployment cost;
- "in-process, N ticks per call": ``sim.run(steps=N, log=None)``, the compiled loop
  running every tick in one call;
- "in-process, one tick per call": the compiled loop called from Python for one tick
  (the floor under ``sim.step``), and ``sim.step`` itself.

Each figure is the best of 5 repeats (C: ``clock_gettime``; Python: ``perf_counter``).
The C program's outputs are checked bit for bit against ``sim.step`` over the first
10,000 ticks before timing. Writes benchmarks/results/export_c.md; needs a C compiler.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import workloads as W
from .palpate_workloads import w1_diagram

HERE = Path(__file__).resolve().parent
REPEATS = 5
CHECK_TICKS = 10_000

TIMER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "@name@.h"

/* argv[1]: ticks to time; stdin: CHECK ticks x N_INPUTS doubles, replayed cyclically while timing.
 * stdout: the outputs of the first CHECK ticks (binary), then on stderr the best ns per tick of REPEATS runs. */
int main(int argc, char **argv)
{
    long ticks = atol(argv[1]), check = @check@;
    double *in = malloc(sizeof(double) * (check * @NAME@_N_INPUTS + 1));
    double out[@NAME@_N_OUTPUTS + 1], sink = 0.0, best = 1e300;
    if (fread(in, sizeof(double), check * @NAME@_N_INPUTS, stdin) != (size_t)(check * @NAME@_N_INPUTS)) return 3;
    @name@_state *s = @name@_new();
    for (long k = 0; k < check; k++) {
        if (@name@_step(s, in + k * @NAME@_N_INPUTS, out) < 0) return 4;
        fwrite(out, sizeof(double), @NAME@_N_OUTPUTS, stdout);
    }
    for (int r = 0; r < @repeats@; r++) {
        struct timespec a, b;
        @name@_reset(s);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (long k = 0; k < ticks; k++) {
            @name@_step(s, in + (k % check) * @NAME@_N_INPUTS, out);
            sink += out[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        double ns = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / ticks;
        if (ns < best) best = ns;
    }
    fprintf(stderr, "%.3f %g\n", best, sink);
    @name@_free(s);
    return 0;
}
"""


def _best(call, repeats=REPEATS) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - t0)
    return best


def _python_outputs(sim, inputs, ticks):
    sim.reset()
    rows = []
    for k in range(ticks):
        given = {name: inputs[k] for name in sim.inputs}
        out = sim.step(**given)
        rows.append(np.concatenate([out[name] for name in sim.outputs]))
    return np.array(rows)


def measure(label, sim, inputs, ticks, cc, folder: Path) -> dict:
    from palpate.diagrams.export import export_c

    name = "bench"
    export = export_c(sim, folder / label.replace(" ", "_"), name=name)
    source = export.header_path.parent / "timer.c"
    source.write_text(TIMER.replace("@name@", name).replace("@NAME@", name.upper())
                      .replace("@check@", str(CHECK_TICKS)).replace("@repeats@", str(REPEATS)))
    exe = export.header_path.parent / "timer"
    subprocess.run([cc, "-O2", "-I", str(export.header_path.parent), str(source), str(export.object_path), "-lm",
                    "-o", str(exe)], check=True)
    data = np.ascontiguousarray(inputs[:CHECK_TICKS], dtype=np.float64)
    done = subprocess.run([str(exe), str(ticks)], input=data.tobytes(), capture_output=True, check=True)
    c_out = np.frombuffer(done.stdout, dtype=np.float64).reshape(CHECK_TICKS, -1)
    py_out = _python_outputs(sim, inputs, CHECK_TICKS)
    if not (c_out.view(np.uint64) == py_out.view(np.uint64)).all():
        raise SystemExit(f"{label}: the C outputs differ from sim.step")
    c_ns = float(done.stderr.split()[0])

    sim.reset()
    run_ns = _best(lambda: (sim.reset(), sim.run(steps=ticks, log=None, progress=False))) / ticks * 1e9
    lay = sim.layout
    args = [0, 1, lay.sched, lay.late, sim.X, sim.P, sim.S, sim.U, lay.gather_index, sim._no_log, sim._no_rows, 1,
            sim._status]
    calls = min(ticks, 200_000)

    def one_tick_calls():
        for k in range(calls):
            args[0] = k
            sim._loop(*args)

    sim.reset()
    tick_ns = _best(one_tick_calls) / calls * 1e9
    steps = min(ticks, 50_000)

    def step_calls():
        sim.reset()
        if sim.inputs:
            name = sim.inputs[0]
            for k in range(steps):
                sim.step(**{name: float(inputs[k % CHECK_TICKS, 0])})
        else:
            for _ in range(steps):
                sim.step()

    step_ns = _best(step_calls, 3) / steps * 1e9
    return {"label": label, "c_step_ns": c_ns, "run_ns": run_ns, "loop_tick_ns": tick_ns, "sim_step_ns": step_ns,
            "blocks": len(lay.blocks)}


def readme_loop():
    sys.path.insert(0, str(HERE.parent / "examples" / "c_deploy"))
    try:
        import readme_loop as module
    finally:
        sys.path.pop(0)
    return module.diagram()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=1_000_000, help="ticks per timed repeat (default 1,000,000)")
    args = parser.parse_args(argv)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        print("bench_export_c: no C compiler (cc or gcc) on PATH", file=sys.stderr)
        return 1
    reference = W.reference(CHECK_TICKS).reshape(-1, 1)
    cases = [
        ("W1 table loop", w1_diagram(exported_reference=True).compile(log=None), reference),
        ("W1 specialized", w1_diagram(exported_reference=True).compile(log=None, specialize=True), reference),
        ("README loop table", readme_loop().compile(log=None), np.zeros((CHECK_TICKS, 0))),
    ]
    with tempfile.TemporaryDirectory(prefix="palpate-bench-export-") as tmp:
        rows = [measure(label, sim, inputs, args.ticks, cc, Path(tmp)) for label, sim, inputs in cases]
    load = os.getloadavg()
    lines = [
        "# The exported C loop against the in-process loop (ns per tick)",
        "",
        f"{args.ticks:,} ticks per repeat, best of {REPEATS}; load average {load[0]:.2f} / {load[1]:.2f} / "
        f"{load[2]:.2f} (1 / 5 / 15 min), {os.cpu_count()} CPUs. C outputs bit-identical to sim.step over "
        f"{CHECK_TICKS:,} ticks.",
        "",
        "| diagram | blocks | C name_step | in-process run (N ticks per call) | loop called per tick from Python "
        "| sim.step |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['label']} | {r['blocks']} | {r['c_step_ns']:.1f} | {r['run_ns']:.1f} | "
                     f"{r['loop_tick_ns']:.0f} | {r['sim_step_ns']:.0f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "export_c.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
