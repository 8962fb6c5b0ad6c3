"""Running a compiled diagram against the wall clock: :class:`RealTimeRunner` and its :class:`TimingReport`.

The schedule: tick ``i``'s deadline is ``t0 + i * period`` on ``clock`` (``t0`` the clock when
``run`` starts). Before each tick the runner sleeps until ``spin`` seconds before the deadline,
then reads the clock in a loop until the deadline has come, then calls ``read()``,
``sim.step(**inputs)`` and ``write(outputs)``. The tick's *lateness* is how long after its
deadline ``sim.step`` started (``read`` included).

Overruns: when a tick's work ends after one or more later deadlines have passed, those
deadlines are *missed*, and ``on_overrun`` says what happens:

- ``"skip"``: they are dropped; the next tick waits for the first deadline still ahead. The
  simulator steps once per executed tick (``sim.k`` counts executed ticks), ``missed``
  counts the dropped deadlines, and ``ticks + missed`` is the number of deadlines that came.
- ``"catch_up"``: their ticks run at once, back to back, until the runner is on time again;
  ``missed`` counts the deadlines that came while an earlier tick was still working (their
  ticks ran late, each once).
- ``"raise"``: :class:`OverrunError`, carrying the report up to the overrun.

Ctrl-C stops the runner between two ticks (it holds SIGINT while running, in the main thread)
and ``run`` returns the report so far with ``interrupted=True``. A block that stops the run
(``sim.stopped_by``) ends it too.

Best effort, restored when ``run`` returns: the runner pins its thread to one CPU (the last
it may use) and asks for real-time scheduling (``SCHED_FIFO``, else a lower nice value); the
report says what it got (``cpu``, ``priority``).
"""

from __future__ import annotations

import array
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from palpate.blocks import checks

__all__ = ["RealTimeRunner", "TimingReport", "OverrunError", "OVERRUN_POLICIES"]

OVERRUN_POLICIES = ("skip", "catch_up", "raise")
_FIFO_PRIORITY = 50
_NICE = -10


class OverrunError(RuntimeError):
    """A tick overran under ``on_overrun="raise"``; ``.report`` is the :class:`TimingReport` up to it."""

    def __init__(self, message: str, report: "TimingReport"):
        super().__init__(message)
        self.report = report


@dataclass
class TimingReport:
    """How a real-time run kept its schedule. Times in seconds.

    ticks: ticks executed. missed: deadlines missed (module docstring: dropped under
    ``"skip"``, run late under ``"catch_up"``). lateness: per executed tick, how long after
    its deadline the step started. step_time: per tick, the time of ``sim.step`` alone;
    work_time: of ``read``, ``step`` and ``write`` together. deadlines: per tick, its
    deadline index (0, 1, 2, ... without misses). period, on_overrun: as run. wall_time:
    from the first deadline to the end. interrupted: stopped by Ctrl-C. stopped_by: the
    block that stopped the run, if one did. cpu, priority: what pinning and real-time
    scheduling obtained.
    """

    period: float
    on_overrun: str
    ticks: int = 0
    missed: int = 0
    lateness: np.ndarray = field(default_factory=lambda: np.zeros(0))
    step_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    work_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    deadlines: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    wall_time: float = 0.0
    interrupted: bool = False
    stopped_by: str | None = None
    cpu: str = "not pinned"
    priority: str = "unchanged"

    def _pct(self, values: np.ndarray, q: float) -> float:
        return float(np.percentile(values, q)) if values.size else math.nan

    @property
    def lateness_p50(self) -> float:
        return self._pct(self.lateness, 50)

    @property
    def lateness_p99(self) -> float:
        return self._pct(self.lateness, 99)

    @property
    def lateness_max(self) -> float:
        return float(self.lateness.max()) if self.lateness.size else math.nan

    @property
    def step_p50(self) -> float:
        return self._pct(self.step_time, 50)

    @property
    def step_p99(self) -> float:
        return self._pct(self.step_time, 99)

    @property
    def work_p99(self) -> float:
        return self._pct(self.work_time, 99)

    def summary(self) -> str:
        """A few lines for a terminal (times in microseconds)."""
        us = 1e6
        end = "interrupted (Ctrl-C)" if self.interrupted else (f"stopped by {self.stopped_by}" if self.stopped_by
                                                                 else "completed")
        return "\n".join([
            f"{self.ticks} ticks at {1 / self.period:g} Hz in {self.wall_time:.3f} s, {self.missed} missed "
            f"({self.on_overrun}), {end}",
            f"lateness p50 {self.lateness_p50 * us:.1f} us, p99 {self.lateness_p99 * us:.1f} us, "
            f"max {self.lateness_max * us:.1f} us",
            f"step p50 {self.step_p50 * us:.1f} us, p99 {self.step_p99 * us:.1f} us; read+step+write p99 "
            f"{self.work_p99 * us:.1f} us",
            f"cpu: {self.cpu}; priority: {self.priority}",
        ])

    def __str__(self) -> str:
        return self.summary()

    def plot(self, bins: int = 60):
        """A matplotlib figure: the lateness histogram (log counts) and its trace over the run, in us."""
        import matplotlib.pyplot as plt

        fig, (hist, trace) = plt.subplots(1, 2, figsize=(10, 3.5), constrained_layout=True)
        late = self.lateness * 1e6
        if late.size:
            hist.hist(late, bins=bins, color="tab:blue")
            hist.set_yscale("log")
            trace.plot(self.deadlines * self.period, late, ".", ms=2, color="tab:blue")
        for ax, label in ((hist, f"p99 {self.lateness_p99 * 1e6:.1f} us"), (trace, None)):
            if late.size and label:
                ax.axvline(self.lateness_p99 * 1e6, color="tab:red", lw=1, label=label)
                ax.legend(loc="upper right")
        hist.set_xlabel("lateness (us)")
        hist.set_ylabel("ticks")
        hist.set_title(f"{self.ticks} ticks at {1 / self.period:g} Hz, {self.missed} missed")
        trace.set_xlabel("deadline (s from start)")
        trace.set_ylabel("lateness (us)")
        trace.set_title("lateness over the run")
        return fig


def _pin_thread():
    """Pin the calling thread to the last CPU it may run on; (what was obtained, how to undo it)."""
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity on this system)", None
    try:
        allowed = os.sched_getaffinity(0)
        cpu = max(allowed)
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        return f"not pinned ({type(exc).__name__}: {exc})", None
    return f"pinned to CPU {cpu} of {sorted(allowed)}", lambda: os.sched_setaffinity(0, allowed)


def _raise_priority():
    """SCHED_FIFO for the calling thread, else a lower nice value; (what was obtained, how to undo it)."""
    reasons = []
    if hasattr(os, "sched_setscheduler"):
        try:
            policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
            priority = min(_FIFO_PRIORITY, os.sched_get_priority_max(os.SCHED_FIFO))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            return (f"SCHED_FIFO priority {priority}",
                    lambda: os.sched_setscheduler(0, policy, param))
        except OSError as exc:
            reasons.append(f"SCHED_FIFO refused ({exc.strerror or exc})")
    if hasattr(os, "setpriority"):
        try:
            nice = os.getpriority(os.PRIO_PROCESS, 0)
            os.setpriority(os.PRIO_PROCESS, 0, _NICE)
            return (f"nice {_NICE} ({'; '.join(reasons)})" if reasons else f"nice {_NICE}",
                    lambda: os.setpriority(os.PRIO_PROCESS, 0, nice))
        except OSError as exc:
            reasons.append(f"nice {_NICE} refused ({exc.strerror or exc})")
    return "unchanged (" + ("; ".join(reasons) or "no scheduling interface on this system") + ")", None


class RealTimeRunner:
    """Steps a simulator once per ``period`` against the wall clock (module docstring).

    Args:
        sim: a compiled :class:`~palpate.diagrams.runtime.Simulator` (or anything with
            ``step(**inputs)`` returning a dict, and ``dt`` when ``period`` is None, such as a
            :class:`~palpate.diagrams.realtime.client.UdpPlant`).
        period: seconds per tick; default ``sim.dt``, the diagram's base period.
        read: called before each step with no arguments; returns a dict of exported inputs
            (or None for none).
        write: called after each step with the dict of exported outputs of the tick.
        on_overrun: ``"skip"``, ``"catch_up"`` or ``"raise"``.
        clock: integer nanoseconds, monotonic (default ``time.perf_counter_ns``).
        sleep: sleeps for a number of seconds (default ``time.sleep``).
        spin: how long before each deadline the runner stops sleeping and reads the clock in a
            loop, s (default 0.2 ms, at most half the period).
        pin, realtime: try CPU pinning and real-time scheduling (default True).
    """

    def __init__(self, sim, period: float | None = None, read=None, write=None, on_overrun: str = "skip",
                 clock=time.perf_counter_ns, sleep=time.sleep, *, spin: float = 2e-4, pin: bool = True,
                 realtime: bool = True):
        if not callable(getattr(sim, "step", None)):
            raise ValueError(f"RealTimeRunner sim must have a step(**inputs) method (a compiled Simulator), "
                             f"got {type(sim).__name__}")
        if period is None:
            period = getattr(sim, "dt", None)
            if period is None:
                raise ValueError("RealTimeRunner period must be given when sim has no dt")
        self.period = checks.positive("RealTimeRunner period", period)
        self.period_ns = max(1, round(self.period * 1e9))
        self.sim = sim
        self.read = None if read is None else checks.callable_("RealTimeRunner read", read)
        self.write = None if write is None else checks.callable_("RealTimeRunner write", write)
        self.on_overrun = checks.one_of("RealTimeRunner on_overrun", on_overrun, OVERRUN_POLICIES)
        self.clock = checks.callable_("RealTimeRunner clock", clock)
        self.sleep = checks.callable_("RealTimeRunner sleep", sleep)
        self.spin_ns = round(min(checks.non_negative("RealTimeRunner spin", spin), self.period / 2) * 1e9)
        self.pin = bool(pin)
        self.realtime = bool(realtime)

    def _limits(self, duration, steps) -> tuple[int | None, int | None]:
        if duration is not None and steps is not None:
            raise ValueError("RealTimeRunner.run takes duration or steps, not both")
        if steps is not None:
            return None, checks.count("RealTimeRunner.run steps", steps, minimum=0)
        if duration is not None:
            duration = checks.non_negative("RealTimeRunner.run duration", duration)
            return math.ceil(duration * 1e9 / self.period_ns - 1e-9), None
        return None, None

    def run(self, duration: float | None = None, steps: int | None = None) -> TimingReport:
        """Run until ``duration`` seconds of deadlines have come, ``steps`` ticks have run, a block stops the
        simulator, or Ctrl-C; returns the :class:`TimingReport` (raises :class:`OverrunError` under
        ``"raise"``). With neither limit it runs until a block stops it or Ctrl-C."""
        max_deadlines, max_ticks = self._limits(duration, steps)
        report = TimingReport(period=self.period, on_overrun=self.on_overrun)
        undo = []
        if self.pin:
            report.cpu, restore = _pin_thread()
            undo.append(restore)
        if self.realtime:
            report.priority, restore = _raise_priority()
            undo.append(restore)
        stop = {"sigint": False}
        previous = None
        if threading.current_thread() is threading.main_thread():
            def on_sigint(signum, frame):
                stop["sigint"] = True
            try:
                previous = signal.signal(signal.SIGINT, on_sigint)
            except ValueError:
                previous = None
        try:
            self._loop(report, max_deadlines, max_ticks, stop)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            for restore in reversed(undo):
                if restore is not None:
                    try:
                        restore()
                    except OSError:
                        pass
        return report

    def _loop(self, report: TimingReport, max_deadlines, max_ticks, stop) -> None:
        clock, sleep, step, read, write = self.clock, self.sleep, self.sim.step, self.read, self.write
        period, spin = self.period_ns, self.spin_ns
        late, stepped, worked, index = array.array("q"), array.array("q"), array.array("q"), array.array("q")
        i = 0                 # the next deadline's index
        counted = 0           # deadlines up to this index are counted as missed already
        missed = 0
        t0 = clock()
        end = t0
        try:
            while (max_ticks is None or len(late) < max_ticks) and (max_deadlines is None or i < max_deadlines):
                if stop["sigint"]:
                    report.interrupted = True
                    break
                deadline = t0 + i * period
                now = clock()
                if now < deadline:
                    rest = deadline - now - spin
                    if rest > 0:
                        sleep(rest * 1e-9)
                        if stop["sigint"]:
                            report.interrupted = True
                            break
                    now = clock()
                    while now < deadline:
                        now = clock()
                inputs = read() if read is not None else None
                started = clock()
                outputs = step(**inputs) if inputs else step()
                stepped_at = clock()
                if write is not None:
                    write(outputs)
                end = clock()
                late.append(started - deadline)
                stepped.append(stepped_at - started)
                worked.append(end - now)
                index.append(i)
                i += 1
                if getattr(self.sim, "stopped_by", None) is not None:
                    report.stopped_by = self.sim.stopped_by
                    break
                passed = (end - t0) // period    # the last deadline that has come (within the duration)
                if max_deadlines is not None:
                    passed = min(passed, max_deadlines - 1)
                if passed >= i:
                    new = passed - max(i - 1, counted)
                    if new > 0:
                        missed += new
                        counted = passed
                    if self.on_overrun == "skip":
                        i = passed + 1
                    elif self.on_overrun == "raise":
                        self._fill(report, late, stepped, worked, index, missed, t0, end)
                        raise OverrunError(
                            f"tick {len(late) - 1} (deadline {i - 1}) ended {(end - t0 - (i - 1) * period) / 1e6:.3f} "
                            f"ms after its deadline, past {passed - i + 1} later deadline(s) of the "
                            f"{self.period * 1e3:g} ms period", report)
        except KeyboardInterrupt:
            report.interrupted = True
        self._fill(report, late, stepped, worked, index, missed, t0, end)

    @staticmethod
    def _fill(report, late, stepped, worked, index, missed, t0, end) -> None:
        report.ticks = len(late)
        report.missed = int(missed)
        report.lateness = np.frombuffer(late, dtype=np.int64).astype(np.float64) * 1e-9
        report.step_time = np.frombuffer(stepped, dtype=np.int64).astype(np.float64) * 1e-9
        report.work_time = np.frombuffer(worked, dtype=np.int64).astype(np.float64) * 1e-9
        report.deadlines = np.frombuffer(index, dtype=np.int64).copy()
        report.wall_time = max(0, end - t0) * 1e-9
