"""What every experiment is built from: its context (options, output folder, sweep backend, progress
bar), its result, its registry entry, and small helpers for the report's prose.

Each experiment module of this package defines ``EXPERIMENT`` (an :class:`Experiment`: its
``run(ctx)`` calls the experiment's own module in ``palpate.diagrams.exploration``, saves its
figures with ``ctx.figure`` and returns an :class:`ExperimentResult`) and ``SINGLE_RUNS``
(its CLI commands). Study functions for ``ctx.sweep`` are module-level so worker processes
can import them.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from palpate.diagrams.io import write_atomically
from palpate.diagrams.sweep import run_sweep, seeds_from


class Progress:
    """One experiment's progress bar (tqdm on stderr), or silence.

    ``enabled``: True, False, or None for "when stderr is a terminal".
    """

    def __init__(self, label: str, enabled: bool | None):
        self._bar = None
        if enabled is None:
            enabled = sys.stderr.isatty()
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=1, desc=f"{label:<14}", unit="run", leave=True, file=sys.stderr,
                             dynamic_ncols=True, mininterval=0.3)

    def total(self, n: int) -> None:
        """Say how many units of work the experiment will report."""
        if self._bar is not None:
            self._bar.reset(total=max(1, int(n)))

    def advance(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def close(self, status: str) -> None:
        if self._bar is not None:
            if status == "ok":
                self._bar.n = self._bar.total
            self._bar.set_postfix_str(status)
            self._bar.close()


@dataclass
class Context:
    """What an experiment's ``run`` gets: the options, the output folder, a sweep backend, a bar."""

    quick: bool
    seed: int
    out: Path
    backend: object
    progress: Progress
    budget_s: float
    figures: list = field(default_factory=list)

    def sweep(self, study: Callable, param_grid=None, seeds=None, on_error: str = "raise", total: bool = True):
        """:func:`palpate.diagrams.sweep.run_sweep` on the run's backend, advancing the bar per point.

        ``total=False`` keeps the bar's total (set it once with ``ctx.progress.total`` for several sweeps).
        """
        seeds = [self.seed] if seeds is None else list(seeds)
        if total:
            self.progress.total((len(param_grid) if param_grid is not None else 1) * len(seeds))
        return run_sweep(study, param_grid, seeds, backend=self.backend,
                         progress=lambda _o: self.progress.advance(), on_error=on_error)

    def seeds(self, count: int) -> list[int]:
        """``count`` seeds from the run's seed: ``seed, seed + 1, ...``."""
        return seeds_from(self.seed, count)

    def figure(self, fig, name: str) -> str:
        """Save a matplotlib figure as ``name`` (a .png) in the output folder, atomically; close it."""
        import matplotlib.pyplot as plt

        path = self.out / name
        save_png_atomically(fig, path)
        plt.close(fig)
        self.figures.append(name)
        return name


def save_png_atomically(fig, path: Path, dpi: int = 120) -> None:
    """Write ``fig`` to ``path`` as a PNG through a temporary file and a rename."""
    write_atomically(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi))


@dataclass
class ExperimentResult:
    """What an experiment gives back.

    values: headline numbers by dotted summary path (``"shape.raster.max_error_mm"``).
    details: further keys of the experiment's summary section (sweep tables, per-seed numbers).
    notes: per headline path, the experiment's own sentence for the report table.
    text: a paragraph (markdown) for the report: what was run and what it showed.
    figures: the PNG files written (set by :func:`reproduce` and :func:`run_single`).
    """

    values: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)
    text: str = ""
    figures: list = field(default_factory=list)   # filled from ctx.figure by the runner


@dataclass(frozen=True)
class Experiment:
    """One experiment of the reproduction: its summary section, title, ``run(ctx)`` and time budgets (s, 2 cores)."""

    key: str                  # meta.experiments key and summary section
    title: str                # what the paper's figure showed
    run: Callable             # run(ctx) -> ExperimentResult
    quick_budget_s: float     # planned wall time with --quick
    full_estimate_s: float    # expected wall time of the full run


@dataclass(frozen=True)
class Single:
    """One CLI experiment command (``palpate scan`` ...): ``run(params: dict, ctx) -> ExperimentResult``."""

    command: str
    run: Callable


def _mean(rows, key):
    """Mean of ``row[key]`` over the rows where it is a finite number, or None."""
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return float(sum(vals) / len(vals)) if vals else None


def _n(count: int, noun: str) -> str:
    """``1 seed``, ``3 seeds``."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _fmt_mean(rows, key, spec=".2f") -> str:
    m = _mean(rows, key)
    return "—" if m is None else format(m, spec)
