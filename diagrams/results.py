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

    ``res["block.port"]`` is an array of shape (samples, width).
    """

    def __init__(self, dt, k, data, columns: dict[str, slice], aliases: dict[str, str],
                 stopped_by=None, stop_tick=None, complete=True):
        self.dt = dt
        self.k = k
        self.t = k * dt
        self._data = data
        self._columns = columns
        self._aliases = aliases
        self.stopped_by = stopped_by
        self.stop_tick = stop_tick
        self.complete = complete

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

    def plot(self, *names: str, ax=None, title: str | None = None, ylabel: str | None = None):
        """Plot the named signals (all logged signals if none) against time; returns the figure."""
        import matplotlib.pyplot as plt

        names = names or tuple(self._columns)
        if ax is None:
            fig, ax = plt.subplots(figsize=(8, 4))
        else:
            fig = ax.figure
        for name in names:
            values = self[name]
            for i in range(values.shape[1]):
                ax.plot(self.t, values[:, i], label=name if values.shape[1] == 1 else f"{name}[{i}]")
        ax.set_xlabel("time [s]")
        if ylabel:
            ax.set_ylabel(ylabel)
        if title:
            ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        return fig

    def __repr__(self) -> str:
        end = f", stopped by {self.stopped_by!r} at tick {self.stop_tick}" if self.stopped_by else ""
        part = "" if self.complete else ", incomplete"
        return f"<Results: {len(self)} samples, {len(self._columns)} signals{end}{part}>"
