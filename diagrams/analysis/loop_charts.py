"""Charts of a loop transfer: the margins marked on a Bode plot, Nichols and Nyquist plots.

All draw through python-control (``bode_plot``, ``nichols_plot``, ``nyquist_plot``) and
return its ``ControlPlot`` (``.figure``, ``.axes``, ``.lines``). Units: magnitude in dB on a
linear dB axis, phase in degrees, frequency in Hz (Bode); a Nichols chart is the open-loop
magnitude in dB against its phase in degrees, with python-control's closed-loop grid; a
Nyquist plot is ``L(e^{j omega dt})`` in the complex plane (real and imaginary parts, no
unit), with the critical point -1 marked, for frequencies up to Nyquist.
"""

from __future__ import annotations

import control
import numpy as np

__all__ = ["mark_margins", "nichols", "nyquist", "new_figure"]


def _omega(frequency_hz):
    return None if frequency_hz is None else 2.0 * np.pi * np.asarray(frequency_hz, dtype=np.float64)


def new_figure(kw: dict) -> None:
    """Start a figure of its own unless the caller passes ``ax=``: python-control draws into the
    current figure when its axes fit, which would overlay one chart on another."""
    if kw.get("ax") is None:
        import matplotlib.pyplot as plt

        kw.pop("ax", None)
        plt.figure()


def _phase_level(line, f_hz: float, phase_deg: float) -> float:
    """The -180 + 360 n deg level nearest to the drawn phase at ``f_hz`` minus ``phase_deg``."""
    x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
    drawn = float(np.interp(np.log(f_hz), np.log(x), y))
    return -180.0 + 360.0 * np.round((drawn - phase_deg + 180.0) / 360.0)


def mark_margins(cplt, m) -> None:
    """Mark the margins ``m`` (a :class:`~palpate.diagrams.analysis.response.Margins`) on a dB/Hz Bode plot.

    Gain margin: a dashed 0 dB line, a red segment from 0 down to ``-m.gain_margin_db`` dB at
    ``m.phase_crossover_hz``; phase margin: a dashed line at the -180 deg level the drawn
    phase uses, a green segment from it to ``level + m.phase_margin_deg`` at ``m.gain_crossover_hz``.
    Every segment gets a gid (``"gain margin"``, ``"phase margin"``); the title gives the values.
    """
    ax_mag, ax_phase = cplt.axes[0, 0], cplt.axes[1, 0]
    ax_mag.axhline(0.0, color="k", ls="--", lw=0.8)
    if np.isfinite(m.gain_margin_db) and np.isfinite(m.phase_crossover_hz):
        f = m.phase_crossover_hz
        for ax in (ax_mag, ax_phase):
            ax.axvline(f, color="tab:red", ls=":", lw=1.0)
        seg, = ax_mag.plot([f, f], [0.0, -m.gain_margin_db], color="tab:red", lw=2.0,
                           label=f"gain margin {m.gain_margin_db:.2f} dB")
        seg.set_gid("gain margin")
    level = -180.0
    if np.isfinite(m.phase_margin_deg) and np.isfinite(m.gain_crossover_hz):
        f = m.gain_crossover_hz
        level = _phase_level(cplt.lines[1, 0][0], f, m.phase_margin_deg)
        for ax in (ax_mag, ax_phase):
            ax.axvline(f, color="tab:green", ls=":", lw=1.0)
        seg, = ax_phase.plot([f, f], [level, level + m.phase_margin_deg], color="tab:green", lw=2.0,
                             label=f"phase margin {m.phase_margin_deg:.2f} deg")
        seg.set_gid("phase margin")
    ax_phase.axhline(level, color="k", ls="--", lw=0.8)
    for ax in (ax_mag, ax_phase):
        if any(line.get_gid() in ("gain margin", "phase margin") for line in ax.get_lines()):
            ax.legend(fontsize=8, loc="lower left")
    gm = "inf" if not np.isfinite(m.gain_margin_db) else f"{m.gain_margin_db:.2f} dB at {m.phase_crossover_hz:.3g} Hz"
    pm = "inf" if not np.isfinite(m.phase_margin_deg) else f"{m.phase_margin_deg:.2f} deg at {m.gain_crossover_hz:.3g} Hz"
    ax_mag.set_title(f"{m.system.name}: gain margin {gm}, phase margin {pm}", fontsize=9)


def nichols(target, frequency_hz=None, **kw):
    """``control.nichols_plot`` of a loop transfer (a python-control system), frequencies in Hz if given."""
    sys = target if isinstance(target, control.LTI) else target.system
    new_figure(kw)
    return control.nichols_plot(sys, _omega(frequency_hz), **kw)


def nyquist(target, frequency_hz=None, **kw):
    """``control.nyquist_plot`` of a loop transfer (a python-control system), frequencies in Hz if given.

    The axes are labelled "Real axis" / "Imaginary axis" by python-control; -1 is its red cross.
    """
    sys = target if isinstance(target, control.LTI) else target.system
    new_figure(kw)
    return control.nyquist_plot(sys, _omega(frequency_hz), **kw)
