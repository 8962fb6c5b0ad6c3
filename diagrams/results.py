"""What a run returns: logged signals against time, with the reason it ended."""

from __future__ import annotations

import difflib

import numpy as np

from .errors import DiagramError


class Results:
    """Signals logged by a run.

    Attributes:
        t: sample times in seconds, ``k * dt``, shape (samples,).
        k: the integer tick of each sample.
        stopped_by: name of the block that ended the run early, or None.
        stop_tick: the last tick that ran when a block stopped the run, or None.
        complete: False when the run failed or was interrupted part-way.

    ``res["block.port"]`` is an array of shape (samples, width); ``res.units``
    maps a signal to the unit its port declares ("m", "N"), where it declares one.
    """

    def __init__(self, dt, k, data, columns: dict[str, slice], aliases: dict[str, str],
                 stopped_by=None, stop_tick=None, complete=True, units: dict[str, str] | None = None):
        self.dt = dt
        self.k = k
        self._t = None
        self._data = data
        self._columns = columns
        self._aliases = aliases
        self.stopped_by = stopped_by
        self.stop_tick = stop_tick
        self.complete = complete
        self.units = {name: unit for name, unit in (units or {}).items() if name in columns}

    @property
    def t(self) -> np.ndarray:
        """Sample times in seconds, ``k * dt`` (computed on first use)."""
        if self._t is None:
            self._t = self.k * self.dt
        return self._t

    @property
    def signals(self) -> list[str]:
        return list(self._columns) + [a for a in self._aliases if self._aliases[a] in self._columns]

    def _column(self, name: str) -> slice:
        key = self._aliases.get(name, name)
        if key not in self._columns:
            close = difflib.get_close_matches(name, self.signals, n=5)
            hint = f"; did you mean {close}?" if close else f"; logged: {self.signals[:20]}"
            raise DiagramError(f"signal {name!r} was not logged{hint}")
        return self._columns[key]

    def __getitem__(self, name: str) -> np.ndarray:
        return self._data[:, self._column(name)]

    def __contains__(self, name: str) -> bool:
        return self._aliases.get(name, name) in self._columns

    def __len__(self) -> int:
        return self.k.size

    def to_pandas(self):
        """A DataFrame indexed by time in seconds; a vector signal gives columns ``name[i]``."""
        import pandas as pd

        cols = {}
        for name, sl in self._columns.items():
            width = sl.stop - sl.start
            for i in range(width):
                cols[name if width == 1 else f"{name}[{i}]"] = self._data[:, sl.start + i]
        return pd.DataFrame(cols, index=pd.Index(self.t, name="t [s]"))

    def unit(self, name: str) -> str | None:
        """The unit of a logged signal (by its name or an exported alias), or None if its port declares none."""
        return self.units.get(self._aliases.get(name, name))

    def plot(self, *names: str, ax=None, title: str | None = None, ylabel: str | None = None,
             units: dict[str, str] | None = None, labels: dict[str, str] | None = None):
        """Plot the named signals (all logged signals if none) against time, one axis per unit; returns the figure.

        units: ``{signal: unit}`` for signals whose ports declare none, or to override
            a declared unit; signals with no unit share one unlabelled axis.
        labels: ``{signal: legend label}`` (a vector signal's entries get ``[i]`` appended).
        ax: one matplotlib axis (only when every signal has one unit), or a sequence of
            as many axes as there are units, in order of first appearance.
        ylabel: the y label when there is one axis (default: the unit).
        """
        import matplotlib.pyplot as plt

        names = names or tuple(self._columns)
        for name in names:
            self._column(name)
        overrides = dict(units or {})
        unknown = [n for n in list(overrides) + list(labels or {}) if n not in names]
        if unknown:
            raise DiagramError(f"plot: units/labels name signals that are not plotted: {unknown}; plotted: {list(names)}")
        groups: dict[str | None, list[str]] = {}
        for name in names:
            groups.setdefault(overrides.get(name, self.unit(name)), []).append(name)
        if ax is None:
            fig, axes = plt.subplots(len(groups), 1, sharex=True, squeeze=False,
                                     figsize=(8, 1.0 + 3.0 * len(groups)))
            axes = list(axes[:, 0])
        else:
            axes = list(ax) if isinstance(ax, (list, tuple)) or hasattr(ax, "flat") else [ax]
            axes = list(np.ravel(np.array(axes, dtype=object)))
            if len(axes) != len(groups):
                found = ", ".join(f"{u or 'no unit'}: {g}" for u, g in groups.items())
                raise DiagramError(f"plot: {len(groups)} units need {len(groups)} axes, got {len(axes)} ({found}); "
                                   "pass ax=None, a sequence of axes, or units= to put them on one axis")
            fig = axes[0].figure
        for axis, (unit, group) in zip(axes, groups.items()):
            for name in group:
                values = self[name]
                label = (labels or {}).get(name, name)
                for i in range(values.shape[1]):
                    axis.plot(self.t, values[:, i], label=label if values.shape[1] == 1 else f"{label}[{i}]")
            if ylabel and len(groups) == 1:
                axis.set_ylabel(ylabel)
            elif unit:
                axis.set_ylabel(f"[{unit}]")
            axis.grid(True, alpha=0.3)
            axis.legend(loc="best", fontsize="small")
        axes[-1].set_xlabel("time [s]")
        if title:
            axes[0].set_title(title)
        if ax is None:
            fig.tight_layout()
        return fig

    def __repr__(self) -> str:
        end = f", stopped by {self.stopped_by!r} at tick {self.stop_tick}" if self.stopped_by else ""
        part = "" if self.complete else ", incomplete"
        return f"<Results: {len(self)} samples, {len(self._columns)} signals{end}{part}>"
