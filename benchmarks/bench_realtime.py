"""Real time and hardware in the loop: the runner's lateness at 1 kHz and the UDP round trip of a served plant.

    python -m benchmarks.bench_realtime [--duration 10] [--write]

1. ``RealTimeRunner`` stepping the W1 loop (PID, plant, 40-tap moving average;
   ``benchmarks.workloads``, reference exported as the input ``ref``) at 1 kHz for
   ``--duration`` seconds: lateness (how long after its deadline each step started)
   p50 / p99 / max, deadlines missed, ``sim.step`` p50 / p99; once with CPU pinning
   and real-time scheduling (what the system granted is reported), once without.
2. The round trip of one ``UdpPlant.step`` on loopback, 20,000 calls after 2,000
   untimed ones: the W1 loop served with one tick a frame; the palpation rig's plant
   (robot, tissue, sensor chain at 5 kHz) served as the hardware-in-the-loop example
   serves it (5 ticks a frame, ``reply="after"``); and, as the floor, a bare UDP echo
   in another process.

Prints a markdown section; ``--write`` also writes ``benchmarks/results/realtime.md``
(and ``.json``) and reassembles RESULTS.md. Say the load: other jobs on the machine
show up in every p99 and max here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from palpate.diagrams.realtime import PlantServer, RealTimeRunner, UdpPlant

from .palpate_workloads import w1_diagram
from .timing import CALLS, WARMUP, call_times_us

HERE = Path(__file__).resolve().parent
US = 1e6

ECHO = """
import os, socket, sys
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    granted = "SCHED_FIFO priority 50"
except (AttributeError, OSError):
    granted = "normal"
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
s.settimeout(30)
print(s.getsockname()[1], granted, flush=True)
while True:
    data, client = s.recvfrom(65536)
    if data == b"stop":
        break
    s.sendto(data, client)
"""


def runner_row(duration: float, best_effort: bool) -> dict:
    sim = w1_diagram(exported_reference=True).compile(log=None, progress=False)
    phase = [0.0]

    def read():
        phase[0] += 2 * math.pi * 1e-3
        return {"ref": math.sin(phase[0])}

    report = RealTimeRunner(sim, period=1e-3, read=read, pin=best_effort, realtime=best_effort).run(duration=duration)
    return {"ticks": report.ticks, "missed": report.missed, "lateness_p50_us": report.lateness_p50 * US,
            "lateness_p99_us": report.lateness_p99 * US, "lateness_max_us": report.lateness_max * US,
            "step_p50_us": report.step_p50 * US, "step_p99_us": report.step_p99 * US, "cpu": report.cpu,
            "priority": report.priority}


def _times(call) -> dict:
    """p50, p99, max of ``call`` in us, timed in a thread pinned and raised to real-time priority where granted."""
    from palpate.diagrams.realtime.runner import _pin_thread, _raise_priority

    undo = [_pin_thread()[1], _raise_priority()[1]]
    try:
        return _timed(call)
    finally:
        for restore in reversed(undo):
            if restore is not None:
                restore()


def _timed(call) -> dict:
    times = call_times_us(call)
    return {"p50_us": float(np.median(times)), "p99_us": float(np.percentile(times, 99)),
            "max_us": float(times.max())}


def served_rtt(diagram, inputs: dict, **server) -> tuple[dict, str]:
    with PlantServer(diagram, **server) as s, UdpPlant(s.address, timeout=1.0) as plant:
        plant.reset()
        row = _times(lambda: plant.step(**inputs))
        row["retried"] = plant.retried
        return row, s.priority


def echo_rtt() -> tuple[dict, str]:
    child = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port, granted = child.stdout.readline().split(maxsplit=1)
        port = int(port)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(1.0)
            sock.connect(("127.0.0.1", port))
            frame = bytes(9 + 8)

            def call():
                sock.send(frame)
                sock.recv(64)

            row = _times(call)
            sock.send(b"stop")
        return row, granted.strip()
    finally:
        child.wait(10)


def palpation_plant():
    from palpate.diagrams.exploration.hil import plant_diagram
    from palpate.plants.fields import HeightMap, StiffnessMap
    from palpate.plants.tissue import Tissue

    axis = np.linspace(-0.01, 0.01, 41)
    return plant_diagram(Tissue(HeightMap(axis, axis, np.zeros((41, 41))), StiffnessMap.uniform(axis, axis, 1500.0),
                                friction=0.3))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="runner lateness at 1 kHz and UDP round trips")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per runner measurement")
    parser.add_argument("--write", action="store_true", help="write benchmarks/results/realtime.md and RESULTS.md")
    args = parser.parse_args(argv)
    load_start = os.getloadavg()[0]
    runs = {"pinned, real-time priority (best effort)": runner_row(args.duration, True),
            "plain (no pinning, normal priority)": runner_row(args.duration, False)}
    w1, w1_priority = served_rtt(w1_diagram(exported_reference=True), {"ref": 0.01})
    rig, rig_priority = served_rtt(palpation_plant(), {"f": np.zeros(3)}, ticks_per_frame=5, reply="after")
    echo, echo_priority = echo_rtt()
    load = os.getloadavg()[0]
    lines = [
        "## Real time: the runner at 1 kHz and the UDP plant",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} by `python -m benchmarks.bench_realtime` (1-minute load "
        f"{load_start:.2f} at the start, {load:.2f} at the end{'; other jobs were running, so p99 and max are pessimistic' if max(load, load_start) > 1.2 else ''}).",
        "",
        f"`RealTimeRunner` stepping the W1 loop at 1 kHz for {args.duration:g} s (lateness: how long after its "
        "deadline each step started):",
        "",
        "| runner | ticks | missed | lateness p50 / p99 / max [us] | step p50 / p99 [us] | granted |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for name, r in runs.items():
        lines.append(f"| {name} | {r['ticks']} | {r['missed']} | {r['lateness_p50_us']:.1f} / "
                     f"{r['lateness_p99_us']:.1f} / {r['lateness_max_us']:.0f} | {r['step_p50_us']:.1f} / "
                     f"{r['step_p99_us']:.1f} | {r['cpu']}; {r['priority']} |")
    lines += [
        "",
        f"Round trip of one `UdpPlant.step` on loopback ({CALLS:,} calls after {WARMUP:,}; the calling thread "
        "pinned and at real-time priority as the runner's, where granted):",
        "",
        "| served plant | p50 [us] | p99 [us] | max [us] | server scheduling |",
        "|---|---:|---:|---:|---|",
        f"| W1 loop, 1 tick a frame | {w1['p50_us']:.1f} | {w1['p99_us']:.1f} | {w1['max_us']:.0f} | {w1_priority} |",
        f"| palpation rig (5 kHz), 5 ticks a frame, reply after | {rig['p50_us']:.1f} | {rig['p99_us']:.1f} | "
        f"{rig['max_us']:.0f} | {rig_priority} |",
        f"| bare UDP echo in another process (the floor) | {echo['p50_us']:.1f} | {echo['p99_us']:.1f} | "
        f"{echo['max_us']:.0f} | {echo_priority} |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        from .run import _assemble, _atomic

        _atomic(HERE / "results" / "realtime.md", text)
        _atomic(HERE / "results" / "realtime.json", json.dumps(
            {"load": [load_start, load], "runner": runs, "rtt": {"w1": w1, "rig": rig, "echo": echo}}, indent=2))
        _assemble(HERE / "RESULTS.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
