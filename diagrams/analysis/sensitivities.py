"""The sensitivity ``S`` and the complementary sensitivity ``T`` of a loop at a point.

For a loop cut at ``at`` with loop transfer ``L`` there (``linearize(d, loop_break=at)``,
negative-feedback sign), ``S = (I + L)^-1`` and ``T = L (I + L)^-1 = I - S``: at an input
port, ``S`` is the transfer from a disturbance added where the port reads to what it reads,
with every loop closed; at an output port, from a disturbance added to the signal to the
signal its readers see. That is how ``S`` is built here: ``linearize(d, inputs=at,
outputs=at)`` of the closed diagram (a perturbation at the point, measured there), no
inversion; ``T = I - S`` on the same states. Every other loop of the diagram stays closed.

``peak`` is the largest gain over frequency (``Ms`` = ||S||_inf, ``Mt`` = ||T||_inf; the
largest singular value for a point wider than 1), at ``peak_hz``: found on the grid of
``points`` log-spaced frequencies from 1e-6 of Nyquist to Nyquist and refined by a bounded
scalar search between the grid neighbours, or at zero frequency when the gain there is larger
(``peak_hz`` = 0: ``T`` of a loop with an integrator has its peak, 1, at DC). ``1 / Ms`` is the smallest distance of ``L``
from -1 (the stability margin of :class:`~palpate.diagrams.analysis.response.Margins`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np
import scipy.optimize

from ..errors import DiagramError
from .response import _default_omega, _Evaluator

__all__ = ["ClosedLoopResponse", "sensitivity", "complementary_sensitivity"]


@dataclass
class ClosedLoopResponse:
    """A closed-loop transfer at a point: ``S`` or ``T``.

    kind: ``"sensitivity"`` or ``"complementary sensitivity"``. at: the point's name.
    system: the python-control model (discrete, ``dt`` s; input and output the point's labels).
    peak: the largest gain over frequency (ratio; ``peak_db`` in dB), at ``peak_hz`` (Hz).
    omega (rad/s), gain: the grid the peak was searched on and the gain there (ratio).
    """

    kind: str
    at: str
    system: control.StateSpace = field(repr=False)
    peak: float
    peak_hz: float
    omega: np.ndarray = field(repr=False)
    gain: np.ndarray = field(repr=False)

    @property
    def peak_db(self) -> float:
        return float(20.0 * np.log10(self.peak))

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega / (2.0 * np.pi)

    def plot(self, frequency_hz=None, **kw):
        """Magnitude of the response in dB on a dB axis against Hz (``control.bode_plot``), the peak marked.

        The magnitude axis stops 100 dB below the peak (deep notches would squash the rest); a
        peak at zero frequency is marked at the left edge. frequency_hz: the frequencies to
        draw (default: the search grid). Keywords go to
        ``control.bode_plot`` (``dB``, ``Hz`` and ``plot_phase`` are fixed). Returns its ``ControlPlot``.
        """
        for fixed, wanted in (("dB", True), ("Hz", True), ("plot_phase", False)):
            if fixed in kw and bool(kw.pop(fixed)) != wanted:
                raise DiagramError(f"ClosedLoopResponse.plot draws the magnitude in dB over Hz; drop {fixed}=")
        omega = self.omega if frequency_hz is None else 2.0 * np.pi * np.asarray(frequency_hz, dtype=np.float64)
        from .loop_charts import new_figure

        new_figure(kw)
        cplt = control.bode_plot(self.system, omega, dB=True, Hz=True, plot_phase=False, **kw)
        ax = cplt.axes[0, 0]
        symbol = "Ms" if self.kind == "sensitivity" else "Mt"
        drawn = np.asarray(cplt.lines[0, 0][0].get_xdata(), dtype=float)
        at = self.peak_hz if self.peak_hz > 0 else float(drawn.min())  # a peak at DC sits at the left edge
        where = f"{self.peak_hz:.3g} Hz" if self.peak_hz > 0 else "0 Hz (DC, drawn at the left edge)"
        db = 0.0 if abs(self.peak_db) < 5e-3 else self.peak_db
        mark, = ax.plot([at], [self.peak_db], "o", color="tab:red",
                        label=f"{symbol} = {db:.2f} dB ({self.peak:.3g}) at {where}")
        mark.set_gid("peak")
        mag = np.asarray(cplt.lines[0, 0][0].get_ydata(), dtype=float)
        floor = self.peak_db - 100.0  # notches (a moving average's zeros) would squash the rest
        if np.nanmin(mag) < floor:
            ax.set_ylim(bottom=floor)
        ax.axhline(0.0, color="k", ls=":", lw=0.8, zorder=-20)
        ax.legend(fontsize=8)
        ax.set_title(f"{self.kind} at {self.at}", fontsize=9)
        return cplt


def _peak(sys: control.StateSpace, points: int) -> tuple[float, float, np.ndarray, np.ndarray]:
    ev = _Evaluator(sys)

    def gain(w):
        G = ev(w)
        if G.shape[0] == 1 and G.shape[1] == 1:
            return np.abs(G[0, 0])
        return np.array([np.linalg.svd(G[:, :, i], compute_uv=False)[0] for i in range(G.shape[2])])

    grid = _default_omega(sys, points)
    if sys.dt:
        grid[-1] = np.pi / sys.dt
    g = gain(grid)
    i = int(np.argmax(g))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = scipy.optimize.minimize_scalar(lambda w: -float(gain(w)[0]), bounds=(lo, hi), method="bounded",
                                         options={"xatol": 1e-12 * hi})
    w, peak = (res.x, -res.fun) if -res.fun > g[i] else (grid[i], g[i])
    dc = float(gain(0.0)[0])  # the supremum may be at zero frequency (T of a loop with an integrator: 1)
    if dc > peak:
        w, peak = 0.0, dc
    return float(peak), float(w / (2.0 * np.pi)), grid, g


def _sensitivity_system(target, at, linearize_kw) -> control.StateSpace:
    from .linearization import linearize

    if not isinstance(at, str):
        raise DiagramError(f"at must be one port name like 'pid.u', got {at!r}")
    if "inputs" in linearize_kw or "outputs" in linearize_kw or "loop_break" in linearize_kw:
        raise DiagramError("sensitivity at a point takes no inputs/outputs/loop_break: the point is `at`")
    return linearize(target, at, at, **linearize_kw)


def sensitivity(target, at: str, *, points: int = 3000, **linearize_kw) -> ClosedLoopResponse:
    """``S = (I + L)^-1`` at the point ``at`` of a Diagram or Simulator (module docstring).

    linearize_kw: ``operating_point``, ``period``, ... as for ``linearize``.
    """
    S = _sensitivity_system(target, at, linearize_kw)
    S = control.ss(S.A, S.B, S.C, S.D, S.dt, inputs=S.input_labels, outputs=S.output_labels,
                   states=S.state_labels, name=f"S at {at.replace('.', '_')}")
    peak, peak_hz, grid, g = _peak(S, points)
    return ClosedLoopResponse("sensitivity", at, S, peak, peak_hz, grid, g)


def complementary_sensitivity(target, at: str, *, points: int = 3000, **linearize_kw) -> ClosedLoopResponse:
    """``T = I - S = L (I + L)^-1`` at the point ``at`` (module docstring)."""
    S = _sensitivity_system(target, at, linearize_kw)
    T = control.ss(S.A, S.B, -S.C, np.eye(S.noutputs) - S.D, S.dt, inputs=S.input_labels,
                   outputs=S.output_labels, states=S.state_labels, name=f"T at {at.replace('.', '_')}")
    peak, peak_hz, grid, g = _peak(T, points)
    return ClosedLoopResponse("complementary sensitivity", at, T, peak, peak_hz, grid, g)
