"""The registry of ``palpate reproduce``: one module per experiment, imported by name.

An experiment that is missing or fails to import is an import error here, so
``palpate reproduce`` and its tests fail loudly; nothing is skipped.
"""

from __future__ import annotations

from . import active, cleft, explore, fig6, scan_stiffness, shape, stability, stiffness
from .base import Context, Experiment, ExperimentResult, Progress, Single, save_png_atomically

EXPERIMENTS: tuple[Experiment, ...] = (
    shape.EXPERIMENT, scan_stiffness.EXPERIMENT, fig6.EXPERIMENT, stiffness.EXPERIMENT, cleft.EXPERIMENT, stability.EXPERIMENT,
    explore.EXPERIMENT, active.EXPERIMENT,
)
"""Every experiment of the reproduction, in the order it runs."""

SINGLE_RUNS: dict[str, Single] = {
    **shape.SINGLE_RUNS, **stiffness.SINGLE_RUNS, **cleft.SINGLE_RUNS, **explore.SINGLE_RUNS,
    **active.SINGLE_RUNS,
}
"""The CLI's experiment commands (``palpate scan`` ...), by command."""


def experiment(key: str) -> Experiment:
    """The experiment of :data:`EXPERIMENTS` with this key."""
    for e in EXPERIMENTS:
        if e.key == key:
            return e
    raise KeyError(f"no experiment {key!r}; known: {', '.join(e.key for e in EXPERIMENTS)}")


__all__ = ["EXPERIMENTS", "SINGLE_RUNS", "experiment", "Context", "Experiment", "ExperimentResult", "Progress",
           "Single", "save_png_atomically"]
