"""Loop-at-a-time margins: each loop of a diagram cut alone, every other loop closed.

For a cascade (an inner velocity loop inside an outer position loop, say), the
margins of one loop are those of its SISO loop transfer with the loop cut at one
point and every other loop left closed: ``linearize(d, loop_break=b)`` for each
break ``b`` (:func:`~palpate.diagrams.analysis.linearization.linearize`), then
:func:`~palpate.diagrams.analysis.response.margins`. Cutting several loops at once
(``loop_break=[inner, outer]``) is something else: the MIMO transfer with all of
them open, whose diagonal entries are *not* these margins.

Each break's model has its own period by default (the slowest rate on its loop);
``period=`` sets one for all.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..diagram import Diagram
from ..errors import DiagramError
from .response import Margins, margins

__all__ = ["LoopMargins", "loop_margins", "MARGIN_COLUMNS"]

MARGIN_COLUMNS = ("break", "gain_margin_db", "phase_margin_deg", "gain_crossover_hz", "phase_crossover_hz",
                  "stability_margin")
"""The columns of :meth:`LoopMargins.to_pandas`, in order (dB, deg, Hz, Hz, |1 + L| min)."""


class LoopMargins(Mapping):
    """A read-only mapping from each break (its port name) to the :class:`Margins` of its loop."""

    def __init__(self, by_break: dict[str, Margins]):
        self._by_break = dict(by_break)

    def __getitem__(self, key: str) -> Margins:
        try:
            return self._by_break[key]
        except KeyError:
            raise KeyError(f"no loop was cut at {key!r}; breaks: {list(self._by_break)}") from None

    def __iter__(self):
        return iter(self._by_break)

    def __len__(self) -> int:
        return len(self._by_break)

    def rows(self) -> list[dict]:
        """One dict per break with the keys of :data:`MARGIN_COLUMNS`."""
        return [{"break": b, "gain_margin_db": m.gain_margin_db, "phase_margin_deg": m.phase_margin_deg,
                 "gain_crossover_hz": m.gain_crossover_hz, "phase_crossover_hz": m.phase_crossover_hz,
                 "stability_margin": m.stability_margin} for b, m in self._by_break.items()]

    def to_pandas(self):
        """A DataFrame, one row per break, columns :data:`MARGIN_COLUMNS`."""
        import pandas as pd

        return pd.DataFrame(self.rows(), columns=list(MARGIN_COLUMNS))

    def __repr__(self) -> str:
        lines = [f"{'break':<24} {'GM [dB]':>9} {'PM [deg]':>9} {'f_gc [Hz]':>10} {'f_pc [Hz]':>10} {'min|1+L|':>9}"]
        for r in self.rows():
            lines.append(f"{r['break']:<24} {r['gain_margin_db']:>9.2f} {r['phase_margin_deg']:>9.2f} "
                         f"{r['gain_crossover_hz']:>10.4g} {r['phase_crossover_hz']:>10.4g} {r['stability_margin']:>9.3f}")
        return "\n".join(lines)


def _shared_target(target, names: list[str]):
    """A Diagram whose loops need finite differences compiled once for every break; anything else as it is."""
    if not isinstance(target, Diagram):
        return target
    from ..compiler import build_layout
    from .linearization import _block_lti
    from .ports import path_blocks, resolve

    layout = build_layout(target)
    on_loops = {n for b in names for n in path_blocks(layout, [], [], [resolve(layout, b, "loop_break")])}
    if all(_block_lti(layout.by_name[n]) is not None for n in on_loops):
        return target
    return target.compile(log=[], progress=False)


def loop_margins(target, breaks, **linearize_kw) -> LoopMargins:
    """Loop-at-a-time margins of ``target`` (Diagram or Simulator) at each of ``breaks`` (module docstring).

    breaks: a port name or a list of them (any point ``loop_break`` takes), each cut alone.
    linearize_kw: ``operating_point``, ``period``, ``fd_step`` ... as for ``linearize``, and
    ``points`` for ``margins``.
    """
    names = [breaks] if isinstance(breaks, str) else list(breaks) if breaks is not None else []
    if not names or not all(isinstance(b, str) for b in names):
        raise DiagramError(f"breaks must be a port name or a non-empty list of port names, got {breaks!r}")
    if len(set(names)) != len(names):
        raise DiagramError(f"breaks names a port twice: {names}")
    if "loop_break" in linearize_kw or "inputs" in linearize_kw or "outputs" in linearize_kw:
        raise DiagramError("loop_margins cuts each of `breaks` alone; it takes no loop_break/inputs/outputs")
    shared = _shared_target(target, names)
    return LoopMargins({b: margins(shared, loop_break=b, **linearize_kw) for b in names})
