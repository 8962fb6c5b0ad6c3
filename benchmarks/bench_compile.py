"""What a first run costs: compile time of W1 and of the paper's loops, cold and from the disk cache.

    python -m benchmarks.bench_compile [--only NAME ...]

Each loop is compiled in a new process twice with ``NUMBA_CACHE_DIR`` and
``PALPATE_CACHE_DIR`` pointed at one fresh temporary folder: "cold" (empty
folder: every kernel's callees and the loop compile) and "cached" (the second
process loads them). Per compile it records the seconds spent building the
diagram, the whole ``compile()``, and inside it the time numba held its LLVM
lock (``numba:llvm_lock``: LLVM's optimisation and code generation; the rest
is numba's bytecode analysis, typing, inlining and lowering, and palpate's
layout and kernel fingerprints). Writes benchmarks/results/compile.md.
Targets (issue 17): cold at most 3 s for W1 and 20 s for any paper loop, cached at most 1 s.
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

_PROFILER = r"""
class Totals(event.Listener):
    def __init__(self, by_name):
        self.by_name, self.open, self.total = by_name, [], {}

    def on_start(self, ev):
        self.open.append(time.perf_counter())

    def on_end(self, ev):
        name = ev.data["name"] if self.by_name else "all"
        self.total[name] = self.total.get(name, 0.0) + time.perf_counter() - self.open.pop()


llvm_lock, passes = Totals(False), Totals(True)
event.register("numba:llvm_lock", llvm_lock)
event.register("numba:run_pass", passes)
llvm = llvm_lock.total


def top_passes(n=6):
    return [(k, round(v, 2)) for k, v in sorted(passes.total.items(), key=lambda kv: -kv[1])[:n]]
"""
"""Per-process totals of numba's LLVM lock (``llvm``) and compiler passes (``top_passes``), for the scripts below."""

_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
import numba
from numba.core import event
import palpate.diagrams
t_import = time.perf_counter() - t0
""" + _PROFILER + r"""which = sys.argv[1]
specialize = which.endswith("-specialized")
t0 = time.perf_counter()
if which.startswith("w1"):
    from benchmarks.palpate_workloads import w1_diagram
    d = w1_diagram()
else:
    from palpate.diagrams.exploration.cleft import phantom_tissue
    from palpate.plants.phantoms import foam_cleft
    tissue = phantom_tissue(foam_cleft())
    if which.startswith("palpation"):
        from palpate.diagrams.exploration.palpation import palpation_diagram
        d = palpation_diagram(tissue)
    elif which.startswith("cleft"):
        from palpate.diagrams.exploration.cleft import cleft_diagram
        d = cleft_diagram(tissue)
    else:
        raise SystemExit(f"unknown loop {which}")
t_build = time.perf_counter() - t0
t0 = time.perf_counter()
sim = d.compile(log=[], progress=False, specialize=specialize)
t_compile = time.perf_counter() - t0
lay = sim.layout
print(json.dumps({"import_s": t_import, "build_s": t_build, "compile_s": t_compile, "llvm_s": llvm.get("all", 0.0),
                  "blocks": len(lay.blocks), "kinds": len(lay.kinds), "variants": len(lay.variants),
                  "passes": top_passes()}))
"""

_SHAPE_SCRIPT = r"""
import json, sys, time
import numba
from numba.core import event
import palpate.diagrams
from palpate.diagrams.diagram import Diagram
""" + _PROFILER + r"""found = {}
real = Diagram.compile


class _Compiled(Exception):
    pass


def compile_once(self, *a, **kw):
    t0 = time.perf_counter()
    sim = real(self, *a, **kw)
    found.update(compile_s=time.perf_counter() - t0, llvm_s=llvm.get("all", 0.0), blocks=len(sim.layout.blocks),
                 kinds=len(sim.layout.kinds), variants=len(sim.layout.variants), specialized=sim.specialized,
                 passes=top_passes())
    raise _Compiled


Diagram.compile = compile_once
from palpate.diagrams.exploration.shape import shape_scan
from palpate.plants.phantoms import kidney_lobe
lobe = kidney_lobe()
try:
    shape_scan(lobe.surface, lobe.bounds, "cycloid", normal=lobe.a_priori_normal, friction=0.2, seed=1,
               specialize=sys.argv[1].endswith("-specialized"))
except _Compiled:
    pass
print(json.dumps(found))
"""

LOOPS = {
    "w1": "W1 (benchmarks), table loop",
    "w1-specialized": "W1, `specialize=True`",
    "palpation-specialized": "palpation (`Palpator`'s default: specialized)",
    "palpation": "palpation, table loop",
    "cleft": "cleft following (`CleftFollower`'s default: table loop)",
    "shape-specialized": "shape scan (`shape_scan`'s defaults, indentation compensation on, with `specialize=True`)",
}


def measure(which: str) -> dict:
    script = _SHAPE_SCRIPT if which.startswith("shape") else _SCRIPT
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, PALPATE_CACHE_DIR=cache, NUMBA_CACHE_DIR=os.path.join(cache, "numba"))
        out = {}
        for label in ("cold", "cached"):
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", script, which], cwd=ROOT, env=env, capture_output=True,
                                  text=True)
            if proc.returncode != 0:
                out[label] = {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
                continue
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
            out[label]["process_s"] = time.perf_counter() - t0
            out[label]["load"] = load
        return out


SEQUENCE = ("palpation-specialized", "cleft", "shape-specialized")


def measure_sequence(loops=SEQUENCE) -> dict:
    """Cold compiles of ``loops`` one after the other in one fresh cache: later loops reuse the called kernels."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, PALPATE_CACHE_DIR=cache, NUMBA_CACHE_DIR=os.path.join(cache, "numba"))
        for which in loops:
            load = os.getloadavg()[0]
            script = _SHAPE_SCRIPT if which.startswith("shape") else _SCRIPT
            proc = subprocess.run([sys.executable, "-c", script, which], cwd=ROOT, env=env, capture_output=True,
                                  text=True)
            if proc.returncode != 0:
                out[which] = {"error": (proc.stderr.strip().splitlines() or ["failed"])[-1]}
                continue
            out[which] = dict(json.loads(proc.stdout.strip().splitlines()[-1]), load=load)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", choices=list(LOOPS), help="measure only these loops")
    ap.add_argument("--sequence-only", action="store_true",
                    help="keep the rows of the last compile.json and measure only the sequence")
    args = ap.parse_args(argv)
    rows = {}
    previous = HERE / "results" / "compile.json"
    if args.sequence_only and previous.exists():
        rows = {k: v for k, v in json.loads(previous.read_text()).items() if k != "sequence"}
    else:
        for which in args.only or LOOPS:
            rows[which] = measure(which)
            print(which, json.dumps(rows[which]), flush=True)
    sequence = measure_sequence()
    print("sequence", json.dumps(sequence), flush=True)
    lines = [
        "## First-run cost: compile time, cold and from the disk cache",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} by `python -m benchmarks.bench_compile` on {os.cpu_count()} cores; "
        "each loop compiled in a new process with fresh `NUMBA_CACHE_DIR` and `PALPATE_CACHE_DIR` (cold), then "
        "again from them (cached). `compile()` is the whole call; LLVM is the part numba spent holding its LLVM "
        "lock (optimisation and machine code), the rest is numba's typing, inlining and lowering plus palpate's "
        "layout. Load is the 1-minute load average when the process started (above 1.2 on 2 cores: other jobs "
        "were running, and the times are longer than on an idle machine).",
        "",
        "| loop | blocks | kinds | table-loop branches | cold compile() [s] | of it LLVM [s] | cached compile() [s] "
        "| load cold / cached |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for which, r in rows.items():
        cold, cached = r.get("cold", {}), r.get("cached", {})
        if "error" in cold or "error" in cached:
            lines.append(f"| {LOOPS[which]} | failed: {cold.get('error') or cached.get('error')} | | | | | | |")
            continue
        lines.append(f"| {LOOPS[which]} | {cold['blocks']} | {cold['kinds']} | {cold['variants']} | "
                     f"{cold['compile_s']:.1f} | {cold['llvm_s']:.1f} | {cached['compile_s']:.2f} | "
                     f"{cold['load']:.1f} / {cached['load']:.1f} |")
    lines += [
        "",
        "The paper's loops compiled cold one after the other in one fresh cache (what a first `palpate reproduce` "
        "meets): kernels of more than `codegen.INLINE_MAX` bytecode instructions are their own cached functions, "
        "so the tissue, sensor, robot and estimator kernels compile once for all loops.",
        "",
        "| order | loop | cold compile() [s] | of it LLVM [s] | load |",
        "|---:|---|---:|---:|---:|",
    ]
    for i, (which, r) in enumerate(sequence.items(), 1):
        if "error" in r:
            lines.append(f"| {i} | {LOOPS[which]} | failed: {r['error']} | | |")
        else:
            lines.append(f"| {i} | {LOOPS[which]} | {r['compile_s']:.1f} | {r['llvm_s']:.1f} | {r['load']:.1f} |")
    lines.append("")
    from .run import _assemble, _atomic

    _atomic(HERE / "results" / "compile.md", "\n".join(lines))
    _atomic(HERE / "results" / "compile.json", json.dumps(dict(rows, sequence=sequence), indent=2))
    _assemble(HERE / "RESULTS.md")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
