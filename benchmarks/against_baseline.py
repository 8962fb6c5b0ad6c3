"""W1 and W2 of this tree against another checkout of palpate, on the same machine at the same time.

    python -m benchmarks.against_baseline BASELINE [--repeats 3]

BASELINE is a checkout (with its own ``.venv``, ``pip install -e .``) of the commit to compare with. Each
tree runs in its own processes, alternately, ``--repeats`` times; each process times the hand-fused
loops and palpate's W1 (table and specialized) and W2 (N = 10, 100, 1000, table loop) in 5 interleaved
rounds of best-of-15, ``run(check_finite=False)`` where the tree has the check, and prints the ratios to
its own hand-fused loops. Ratios, not times, are compared: both trees' hand-fused loops are the same code.
Writes benchmarks/results/against_baseline.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

PROBE = r'''
import inspect, json, time
import numpy as np
from benchmarks import hand_fused as H
from benchmarks.palpate_workloads import w1_diagram, w2_diagram

N = 10000


def best(fn, reps=15):
    b = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        b = min(b, time.perf_counter() - t0)
    return b


def runner(d, sig, spec=False):
    sim = d.compile(log=[sig], specialize=spec)
    kw = {"check_finite": False} if "check_finite" in inspect.signature(sim.run).parameters else {}

    def once():
        sim.reset()
        sim.run(steps=N, **kw)
    return once


calls = {"hand_w1": lambda: H.w1_hand_fused(N), "w1": runner(w1_diagram(), "plant.y"),
         "w1_spec": runner(w1_diagram(), "plant.y", True)}
for nb in (10, 100, 1000):
    d, sig = w2_diagram(nb)
    calls[f"hand_w2_{nb}"] = (lambda nb=nb: H.w2_hand_fused(nb, N))
    calls[f"w2_{nb}"] = runner(d, sig)
for f in calls.values():
    f()
res = {k: np.inf for k in calls}
for _ in range(5):
    for k, f in calls.items():
        res[k] = min(res[k], best(f))
out = {"w1": res["w1"] / res["hand_w1"], "w1_spec": res["w1_spec"] / res["hand_w1"]}
for nb in (10, 100, 1000):
    out[f"w2_{nb}"] = res[f"w2_{nb}"] / res[f"hand_w2_{nb}"]
print(json.dumps(out))
'''

COLUMNS = [("w1", "W1 table"), ("w1_spec", "W1 specialized"), ("w2_10", "W2 N=10"), ("w2_100", "W2 N=100"),
           ("w2_1000", "W2 N=1000")]


def _ratios(tree: Path) -> dict:
    python = tree / ".venv" / "bin" / "python"
    done = subprocess.run([str(python), "-c", PROBE], cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)),
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _commit(tree: Path) -> str:
    return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("baseline", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    trees = {"baseline": args.baseline.resolve(), "this tree": ROOT}
    rows = []
    load = [os.getloadavg()[0]]
    for _ in range(args.repeats):
        for label, tree in trees.items():
            rows.append((label, _ratios(tree)))
            print(label, rows[-1][1], flush=True)
    load.append(os.getloadavg()[0])
    lines = [f"# W1 and W2 against a baseline checkout ({_commit(trees['baseline'])}) on one machine",
             "",
             f"`python -m benchmarks.against_baseline` at {_commit(ROOT)}; x86_64, 2 cores; 1-minute load "
             f"{load[0]:.2f} at the start, {load[1]:.2f} at the end. Ratios to each process's own hand-fused "
             "loop (the same code in both trees), one row per process, the trees alternating.",
             "",
             "| tree | " + " | ".join(c for _, c in COLUMNS) + " |",
             "|---|" + "---:|" * len(COLUMNS)]
    lines += [f"| {label} | " + " | ".join(f"{r[k]:.2f}" for k, _ in COLUMNS) + " |" for label, r in rows]
    (HERE / "results" / "against_baseline.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
