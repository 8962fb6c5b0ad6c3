"""Real-time path: the latency of one ``sim.step(name=value)`` and of ``set_param``, against the compiled tick.

    python -m benchmarks.bench_step

The W1 loop (PID, plant, 40-tap moving average; ``benchmarks.workloads``) with
its reference exported as an input and the plant's output as an output. Each
figure is the median and the 99th percentile of 20,000 timed calls after 2,000
untimed ones (``time.perf_counter_ns``), in one process; "compiled tick" is
the generated loop called directly for one tick, the floor under ``step``.
``step`` is measured for every input type its fast path takes (Python and numpy
scalars, 0-d and 1-d arrays, lists, tuples). Targets (issue 27): ``step``
median at most 3 us and p99 at most 10 us for every input type (issue 17: 5 and
20 us for a float); ``set_param`` fast path at most 10 us. Writes
benchmarks/results/step.md.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from .palpate_workloads import w1_diagram
from .run import _assemble, _atomic
from .timing import CALLS, WARMUP, call_times_us

HERE = Path(__file__).resolve().parent
STEP_INPUTS = {
    "0.01": 0.01, "1 (int)": 1, "np.float64(0.01)": np.float64(0.01), "np.float32(0.01)": np.float32(0.01),
    "np.int16(1)": np.int16(1), "np.array(0.01) (0-d)": np.array(0.01), "np.array([0.01])": np.array([0.01]),
    "np.array([1], dtype=np.int32)": np.array([1], dtype=np.int32), "[0.01] (list)": [0.01],
    "(0.01,) (tuple)": (0.01,),
}
"""One value of every input type ``step``'s fast path takes, for the one-value input ``ref``."""


def latency_us(call) -> tuple[float, float]:
    times = call_times_us(call)
    return float(np.median(times)), float(np.percentile(times, 99))


def main(argv=None) -> int:
    sim = w1_diagram(exported_reference=True).compile(log=None)
    lay = sim.layout
    args = (0, 1, lay.sched, lay.late, sim.X, sim.P, sim.S, sim.U, lay.gather_index, sim._no_log, sim._no_rows, 1,
            sim._status)
    rows = {
        "compiled tick (the loop called directly)": latency_us(lambda: sim._loop(*args)),
        **{f"sim.step(ref={label})": latency_us(lambda value=value: sim.step(ref=value))
           for label, value in STEP_INPUTS.items()},
        "sim.set_param('pid.kp', 150.0) (fast path; PID repacks its coefficients)": latency_us(
            lambda: sim.set_param("pid.kp", 150.0)),
        "sim.set_param('pid.kp', np.array(150.0)) (fast path, an array)": latency_us(
            lambda: sim.set_param("pid.kp", np.array(150.0))),
        "sim.set_param('pid.kp', [150.0]) (full validation: a list)": latency_us(
            lambda: sim.set_param("pid.kp", [150.0])),
        "sim.set_input('ref', 0.01)": latency_us(lambda: sim.set_input("ref", 0.01)),
    }
    load = os.getloadavg()[0]
    lines = [
        "## Real-time path: step() and set_param() latency",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} by `python -m benchmarks.bench_step` (1-minute load {load:.2f} at the "
        f"end{'; other jobs were running, so the p99 figures are pessimistic' if load > 1.2 else ''}). "
        f"Median and 99th percentile of {CALLS:,} calls after {WARMUP:,} untimed ones.",
        "",
        "| call | median [us] | p99 [us] |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {med:.2f} | {p99:.2f} |" for name, (med, p99) in rows.items()]
    step_med, step_p99 = rows["sim.step(ref=0.01)"]
    sp_med = rows["sim.set_param('pid.kp', 150.0) (fast path; PID repacks its coefficients)"][0]
    steps = {k: v for k, v in rows.items() if k.startswith("sim.step(")}
    worst_med = max(steps.values(), key=lambda v: v[0])
    worst_p99 = max(steps.values(), key=lambda v: v[1])
    lines += [
        "",
        f"Targets (issue 27), every input type: step median <= 3 us ({'met' if worst_med[0] <= 3 else 'missed'}: "
        f"at most {worst_med[0]:.2f} us), p99 <= 10 us ({'met' if worst_p99[1] <= 10 else 'missed'}: at most "
        f"{worst_p99[1]:.2f} us); issue 17's float target, median <= 5 us and p99 <= 20 us: "
        f"{'met' if step_med <= 5 and step_p99 <= 20 else 'missed'} ({step_med:.2f} / {step_p99:.2f} us). `step` "
        "binds each exported input once; a number of any numeric type, a 0-d array, or a 1-d array, list or tuple "
        "of the input's width is checked (NaN, width) and written straight into the parameters, every input "
        "before any is applied; anything else takes the validated path and its message. "
        f"set_param fast path <= 10 us: {'met' if sp_med <= 10 else 'missed'} ({sp_med:.1f} us). The fast path "
        "takes a plain float or int for a one-value parameter, or a float64 array of the declared shape, checks "
        "NaN (and infinities where the parameter is declared finite) and the packed size, and calls the block's "
        "`pack_params`, which for the PID is plain Python arithmetic per channel; anything else (a list, a "
        "value that needs broadcasting, a value the fast path refuses) goes through the full validation.",
        "",
    ]
    text = "\n".join(lines)
    _atomic(HERE / "results" / "step.md", text)
    _atomic(HERE / "results" / "step.json", json.dumps({"load": load, "rows": rows}, indent=2))
    _assemble(HERE / "RESULTS.md")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
