"""``palpate reproduce``: run the paper's experiments, write the figures, summary.json and report.md.

:func:`reproduce` runs every experiment of
:data:`palpate.diagrams.exploration.experiments.EXPERIMENTS`, one after the other, each with its own progress bar, and writes into
the output folder:

* one PNG per figure (``fig06_...png``, ``fig09_...png``, ...), as each experiment finishes;
* ``summary.json``: every headline number, in the schema of :mod:`palpate.diagrams.exploration.summary`;
* ``report.md`` (:mod:`palpate.diagrams.exploration.report`): the paper's numbers beside this
  run's with a sentence on each, then what each experiment did, its figures and its time.

``summary.json`` and ``report.md`` are rewritten (atomically) after every
experiment, so what finished is kept whatever happens next. An experiment that
raises is *failed* (recorded with its error; the others still run; exit code 1);
one that cannot be imported fails the whole command before anything runs;
Ctrl-C marks the running one *interrupted*, the rest *not run*, writes the
files and returns 130.

Adding an experiment is one module in ``experiments/`` with an ``EXPERIMENT``
entry (its key, the summary section; its title; a ``run(ctx)`` that calls the
experiment's module, saves its figures with ``ctx.figure`` and returns an
``ExperimentResult``; its time budgets), imported by the registry in
``experiments/__init__.py``. Parameter points run
through ``ctx.sweep`` (local processes, or the Dask cluster of ``--dask``).
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from palpate.diagrams.sweep import InProcess, make_backend

from . import summary as S
from .experiments import EXPERIMENTS, SINGLE_RUNS, Context, Experiment, ExperimentResult, Progress
from .report import duration, report_markdown

QUICK_BUDGET_S = 180.0
"""``--quick`` must finish within this on a 2-core machine (CI runs it)."""


def _versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("palpate", "numpy", "numba", "scipy", "control", "matplotlib", "dask", "distributed"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    if out["palpate"] is None:
        out["palpate"] = "unknown"
    return out


def expected_full_time_s(experiments=None) -> float:
    """Expected wall time of a full run (every experiment), 2 cores."""
    return float(sum(e.full_estimate_s for e in (EXPERIMENTS if experiments is None else experiments)))


@dataclass
class Run:
    """The outcome of :func:`reproduce`: its exit code, summary and the files it wrote."""

    exit_code: int
    summary: dict
    out: Path
    files: list


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _accept(summary: dict, exp: Experiment, result: ExperimentResult) -> list[str]:
    """Put an experiment's numbers into ``summary``; the schema problems they raise (then none are kept)."""
    if not isinstance(result, ExperimentResult):
        return [f"run() returned {type(result).__name__}, not an ExperimentResult"]
    values = {}
    for path, value in result.values.items():
        if path not in S.FIELD_BY_PATH:
            return [f"{path} is not a key of the summary schema"]
        if S.FIELD_BY_PATH[path].experiment != exp.key:
            return [f"{path} belongs to experiment {S.FIELD_BY_PATH[path].experiment!r}"]
        values[path] = None if value is None else _plain(value)
    details = _plain(dict(result.details))

    def apply(target: dict) -> None:
        section = target.setdefault(exp.key, {})
        section.update(details)
        for path, value in values.items():
            S.put(target, path, value)

    trial = _deep_copy(summary)
    apply(trial)
    trial["meta"]["experiments"][exp.key]["status"] = "ok"
    mine = tuple(f.path for f in S.FIELDS if f.experiment == exp.key)
    problems = [p for p in S.validate(trial) if p.startswith(mine)] if mine else []
    if not problems:
        apply(summary)
    return problems


def _deep_copy(obj):
    if isinstance(obj, dict):
        return {k: _deep_copy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_deep_copy(v) for v in obj]
    return obj


def _plain(value):
    """JSON-ready: numpy scalars and arrays to floats and lists, non-finite floats to None."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if np is not None and isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if np is not None and isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def reproduce(out: Path, quick: bool = False, seed: int = 0, *, scheduler=None, workers: int | None = None,
              experiments=None, progress: bool | None = None, log: Callable[[str], None] | None = None) -> Run:
    """Run the experiments and write figures, ``summary.json`` and ``report.md`` into ``out``.

    Args:
        out: output folder (created).
        quick: the reduced sizes CI runs (under :data:`QUICK_BUDGET_S` on 2 cores).
        seed: base seed; every random draw of every experiment derives from it.
        scheduler: a Dask scheduler address (``tcp://host:8786``) or ``distributed.Client``
            to run the parameter points on; default local processes.
        workers: local worker processes (default one per core; 1 runs in this process).
        experiments: the experiments to run (default :data:`EXPERIMENTS`).
        progress: draw a progress bar per experiment (None: when stderr is a terminal).
        log: where to print one line per experiment (default stderr).

    Returns a :class:`Run`; its ``exit_code`` is 0 (all finished), 1 (an
    experiment failed) or 130 (interrupted). A scheduler that cannot be reached
    raises :class:`palpate.diagrams.sweep.SweepError` before anything runs.
    """
    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    experiments = list(EXPERIMENTS if experiments is None else experiments)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    summary = S.empty_summary()
    summary["meta"] = {
        "seed": int(seed), "quick": bool(quick), "wall_time_s": 0.0,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": _versions(), "platform": platform.platform(), "cpus": os.cpu_count(),
        "command": ["palpate", "reproduce"] + (["--quick"] if quick else []) + ["--seed", str(seed)],
        "backend": None,
        "expected_wall_time_s": (sum(e.quick_budget_s for e in experiments) if quick
                                 else expected_full_time_s(experiments)),
        "experiments": {e.key: {"title": e.title, "status": "not_run", "reason": None, "wall_time_s": None,
                                "budget_s": e.quick_budget_s if quick else e.full_estimate_s,
                                "figures": []} for e in experiments},
    }
    results: dict[str, ExperimentResult] = {}
    tracebacks: dict[str, str] = {}
    backend = make_backend(workers, scheduler)
    summary["meta"]["backend"] = backend.name
    exit_code = 0
    try:
        for exp in experiments:
            info = summary["meta"]["experiments"][exp.key]
            bar = Progress(exp.key, progress)
            ctx = Context(quick=quick, seed=seed, out=out, backend=backend, progress=bar,
                          budget_s=info["budget_s"])
            t0 = time.perf_counter()
            status = "failed"
            try:
                result = exp.run(ctx)
                problems = _accept(summary, exp, result)
                if problems:
                    raise ValueError("its numbers do not follow the summary schema: " + "; ".join(problems))
                results[exp.key] = result
                status = "ok"
            except KeyboardInterrupt:
                status = "interrupted"
                info["reason"] = "stopped by Ctrl-C"
                raise
            except Exception as exc:  # noqa: BLE001 - recorded; the other experiments still run
                info["reason"] = _one_line(exc)
                tracebacks[exp.key] = traceback.format_exc()
                exit_code = 1
            finally:
                bar.close(status)
                info.update(status=status, wall_time_s=round(time.perf_counter() - t0, 3),
                            figures=list(ctx.figures))
                if status != "interrupted":
                    log(f"{exp.key}: {status} in {duration(info['wall_time_s'])}"
                        + (f" ({info['reason']})" if info["reason"] else ""))
                    _write(out, summary, results, tracebacks, started)
    except KeyboardInterrupt:
        exit_code = 130
        log("palpate: interrupted; keeping what finished")
    finally:
        try:
            backend.close()
        finally:
            files = _write(out, summary, results, tracebacks, started)
    return Run(exit_code, summary, out, files)


def _write(out: Path, summary: dict, results: dict, tracebacks: dict, started: float) -> list:
    """Write ``summary.json`` and ``report.md`` (atomically); the files of the run so far."""
    from palpate.diagrams.io import write_text_atomically

    summary["meta"]["wall_time_s"] = round(time.perf_counter() - started, 3)
    S.write_summary(out / "summary.json", summary)
    write_text_atomically(out / "report.md", report_markdown(summary, results, tracebacks))
    figures = [f for e in summary["meta"]["experiments"].values() for f in e["figures"]]
    return ["summary.json", "report.md"] + figures


def run_single(command: str, params: dict, out: Path, progress: bool | None = None) -> ExperimentResult:
    """Run one CLI experiment command with checked ``params``; figures go into ``out``."""
    single = SINGLE_RUNS[command]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bar = Progress(command, progress)
    ctx = Context(quick=bool(params.get("quick", False)), seed=int(params.get("seed", 0)), out=out,
                  backend=InProcess(), progress=bar, budget_s=math.inf)
    status = "failed"
    try:
        result = single.run(params, ctx)
        status = "ok"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        bar.close(status)
    result.figures = list(ctx.figures)
    return result
