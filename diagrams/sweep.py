"""Parameter sweeps: one study over a grid of parameters and seeds, run in parallel.

A *study* is a plain function ``study(**params, seed=seed) -> value`` defined at
module level (so another process can import it by name), whose value depends
only on its arguments (every random draw comes from ``seed``) and pickles
(numbers, arrays, dicts of them). :func:`run_sweep` calls it once per point of
``grid(...) x seeds`` and returns the values in the order of the points,
whatever order they finished in. Where the calls run is a *backend*:

* :class:`InProcess`: one after the other in this process (``workers=1``);
* :class:`LocalProcesses` (the default): a ``concurrent.futures``
  process pool of fresh ("spawn") interpreters, one per core by default;
* :class:`DaskCluster`: an existing ``dask.distributed`` cluster given by its
  scheduler address (``tcp://host:8786``) or a ``distributed.Client``; its
  workers must have palpate installed (same version).

The values are the same on every backend: a point's value is a function of the
study, its parameters and its seed, nothing else. Ctrl-C (KeyboardInterrupt)
stops a sweep: the local workers are terminated, the Dask futures cancelled,
and the interrupt propagates. A study that raises is recorded per point
(``on_error="record"``) or re-raised as :class:`SweepError` naming the point
(the default).

    >>> from diagrams.sweep import grid, run_sweep
    >>> res = run_sweep(my_study, grid(friction=[0.02, 0.1, 0.3]), seeds=[0, 1, 2])
    >>> res.table()   # one dict per point: friction, seed, and the value's fields
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field


class SweepError(RuntimeError):
    """A sweep that could not run, or a study that raised at a point (named in the message)."""


@dataclass(frozen=True)
class Point:
    """One call of a study: its place in the sweep, its parameters and its seed."""

    index: int
    params: dict
    seed: int


@dataclass
class Outcome:
    """What one point gave: its value, or the error it raised (then ``value`` is None)."""

    point: Point
    value: object = None
    error: str | None = None
    wall_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass
class SweepResult:
    """The outcomes of a sweep, in the order of its points."""

    outcomes: list[Outcome] = field(default_factory=list)
    backend: str = ""

    def __len__(self) -> int:
        return len(self.outcomes)

    @property
    def values(self) -> list:
        """The values, in point order (None where a point failed)."""
        return [o.value for o in self.outcomes]

    @property
    def errors(self) -> list[Outcome]:
        return [o for o in self.outcomes if not o.ok]

    def table(self) -> list[dict]:
        """One row per point: its parameters, ``seed``, and the value's fields (or ``value``)."""
        rows = []
        for o in self.outcomes:
            row = dict(o.point.params, seed=o.point.seed)
            if isinstance(o.value, dict):
                row.update(o.value)
            else:
                row["value"] = o.value
            if o.error is not None:
                row["error"] = o.error.strip().splitlines()[-1]
            rows.append(row)
        return rows


def grid(**axes: Iterable) -> list[dict]:
    """The Cartesian product of named axes, the last axis varying fastest.

    ``grid(eps=[1, 2], step_min=[0.5, 1])`` is ``[{eps: 1, step_min: 0.5},
    {eps: 1, step_min: 1}, {eps: 2, step_min: 0.5}, {eps: 2, step_min: 1}]``;
    ``grid()`` is ``[{}]`` (one point without parameters).
    """
    names = list(axes)
    values = []
    for name in names:
        v = list(axes[name]) if not isinstance(axes[name], (str, bytes)) else [axes[name]]
        if not v:
            raise ValueError(f"sweep axis {name!r} has no values")
        values.append(v)
    return [dict(zip(names, combo)) for combo in itertools.product(*values)]


def seeds_from(base: int, count: int) -> list[int]:
    """``count`` seeds starting at ``base``: ``[base, base + 1, ...]``."""
    if count < 1:
        raise ValueError(f"a sweep needs at least one seed, got count={count}")
    return [int(base) + i for i in range(count)]


def points(param_grid: Sequence[dict], seeds: Iterable[int]) -> list[Point]:
    """Every (parameters, seed) pair, parameters outer, seeds inner."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    return [Point(i, dict(p), s) for i, (p, s) in enumerate(itertools.product(param_grid, seeds))]


def run_point(study: Callable, params: dict, seed: int) -> tuple:
    """Call ``study(**params, seed=seed)``; return ``(value, error, wall_time_s)``. Runs on the workers."""
    t0 = time.perf_counter()
    try:
        value = study(**params, seed=seed)
    except Exception:  # noqa: BLE001 - recorded per point, the sweep goes on
        return None, traceback.format_exc(), time.perf_counter() - t0
    return value, None, time.perf_counter() - t0


WATCHDOG_PERIOD_S = 1.0


def _exit_when_orphaned(parent: int, period: float) -> None:
    while True:
        time.sleep(period)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(parent: int) -> None:
    """A local worker leaves Ctrl-C to the parent (which terminates it), draws no progress bars,
    and exits within :data:`WATCHDOG_PERIOD_S` of its parent's death (a watchdog thread), so that
    a parent killed outright leaves no worker behind."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["TQDM_DISABLE"] = "1"
    if os.getppid() != parent:  # the parent died while this worker was starting
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent, WATCHDOG_PERIOD_S), daemon=True,
                     name="palpate-orphan-watchdog").start()


# -- backends --------------------------------------------------------------------


class InProcess:
    """Run every point here, one after the other."""

    name = "in-process"

    def map(self, study: Callable, pts: list[Point], done: Callable[[Outcome], None]) -> None:
        for p in pts:
            done(Outcome(p, *run_point(study, p.params, p.seed)))

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalProcesses(InProcess):
    """A pool of ``workers`` fresh local processes, started on first use and kept until :meth:`close`."""

    def __init__(self, workers: int | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers or os.cpu_count() or 1
        self.name = f"local processes ({self.workers})"
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_worker_init, initargs=(os.getpid(),))
        return self._pool

    def map(self, study, pts, done):
        try:  # Ctrl-C while submitting (spawning workers) must stop the workers too
            pool = self._executor()
            pending = {pool.submit(run_point, study, p.params, p.seed): p for p in pts}
            while pending:
                finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)  # wakes for Ctrl-C
                for fut in finished:
                    p = pending.pop(fut)
                    try:
                        done(Outcome(p, *fut.result()))
                    except Exception as exc:
                        if isinstance(exc, SweepError):
                            raise
                        done(Outcome(p, None, f"{type(exc).__name__}: {exc}", 0.0))
        except BaseException:
            self.terminate()
            raise

    def terminate(self) -> None:
        """Stop the workers now, running points included."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        procs += [p for p in (getattr(pool, "_processes", None) or {}).values() if p not in procs]
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(timeout=5)
            if proc.is_alive():  # SIGTERM not acted on in time: no point may outlive a Ctrl-C
                proc.kill()
                proc.join(timeout=5)

    def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)


def _retire_failed_client(exc: BaseException, client_type) -> None:
    """Mark the half-built ``distributed.Client`` of a failed connection closed, so that its ``__del__`` (at
    garbage collection or exit) does not try to close it against the unreachable scheduler and print a traceback."""
    tb = exc.__traceback__
    while tb is not None:
        client = tb.tb_frame.f_locals.get("self")
        if isinstance(client, client_type) and getattr(client, "status", None) != "closed":
            try:
                client._loop_runner.stop()
            except Exception:  # noqa: BLE001 - best effort: the client never connected
                pass
            client.status = "closed"
        tb = tb.tb_next


class DaskCluster(InProcess):
    """An existing ``dask.distributed`` cluster: a scheduler address or a ``distributed.Client``."""

    def __init__(self, scheduler, timeout: float = 10.0):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise SweepError("running on a Dask cluster needs dask.distributed: pip install 'dask[distributed]'") from exc
        if isinstance(scheduler, Client):
            self.client, self._own = scheduler, False
        else:
            address = str(scheduler)
            if "://" not in address:
                raise SweepError(f"a Dask scheduler address looks like tcp://host:8786, got {address!r}")
            try:
                self.client, self._own = Client(address, timeout=f"{timeout}s", set_as_default=False), True
            except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, ValueError by transport
                _retire_failed_client(exc, Client)
                raise SweepError(f"cannot connect to the Dask scheduler at {address}: "
                                 f"{type(exc).__name__}: {exc}".rstrip(": ")) from None
        self.name = f"dask ({self.client.scheduler.address})"

    def map(self, study, pts, done):
        from distributed import as_completed

        futures = {}
        for p in pts:
            fut = self.client.submit(run_point, study, p.params, p.seed, pure=False)
            futures[fut.key] = (fut, p)
        try:
            for fut in as_completed([f for f, _ in futures.values()], loop=self.client.loop):
                p = futures[fut.key][1]
                try:
                    done(Outcome(p, *fut.result()))
                except Exception as exc:
                    if isinstance(exc, SweepError):
                        raise
                    done(Outcome(p, None, f"{type(exc).__name__}: {exc}", 0.0))
        except BaseException:
            self.client.cancel([f for f, _ in futures.values()])
            raise

    def close(self) -> None:
        if self._own:
            self.client.close()


def make_backend(workers: int | None = None, scheduler=None):
    """The backend for these options: a Dask cluster if ``scheduler``, else local processes (1: in process)."""
    if scheduler:
        return DaskCluster(scheduler)
    if workers == 1:
        return InProcess()
    return LocalProcesses(workers)


def run_sweep(study: Callable, param_grid: Sequence[dict] | None = None, seeds: Iterable[int] = (0,), *,
              backend=None, workers: int | None = None, scheduler=None,
              progress: Callable[[Outcome], None] | None = None, on_error: str = "raise") -> SweepResult:
    """Run ``study`` at every point of ``param_grid x seeds``; values in point order.

    Args:
        study: ``study(**params, seed=seed) -> value``, importable by name from another process.
        param_grid: a list of parameter dicts, e.g. from :func:`grid` (default: one point, no parameters).
        seeds: the seeds every parameter point is run with.
        backend: a backend to reuse (:func:`make_backend`); it stays open. Otherwise one is made
            from ``workers`` / ``scheduler`` and closed at the end.
        progress: called with each :class:`Outcome` as it finishes (in completion order).
        on_error: ``"raise"`` a :class:`SweepError` for the first failed point after all have run,
            or ``"record"`` it in the result and go on.
    """
    if on_error not in ("raise", "record"):
        raise ValueError(f"on_error must be 'raise' or 'record', got {on_error!r}")
    if not callable(study):
        raise TypeError(f"study must be callable, got {type(study).__name__}")
    pts = points(grid() if param_grid is None else list(param_grid), seeds)
    own = backend is None
    if own:
        backend = InProcess() if len(pts) == 1 and not scheduler else make_backend(workers, scheduler)
    outcomes: list[Outcome | None] = [None] * len(pts)

    def done(outcome: Outcome) -> None:
        outcomes[outcome.point.index] = outcome
        if progress is not None:
            progress(outcome)

    try:
        backend.map(study, pts, done)
    finally:
        if own:
            backend.close()
    result = SweepResult([o for o in outcomes if o is not None], backend.name)
    if on_error == "raise" and result.errors:
        bad = result.errors[0]
        last = bad.error.strip().splitlines()[-1]
        raise SweepError(f"{getattr(study, '__name__', study)} failed at {bad.point.params} seed {bad.point.seed} "
                         f"({len(result.errors)} of {len(pts)} points failed): {last}")
    return result
