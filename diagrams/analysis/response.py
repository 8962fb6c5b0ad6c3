"""Frequency response, stability margins and poles, as plain data, plotted by python-control.

Each function takes either a python-control LTI system (e.g. from
:func:`~palpate.diagrams.analysis.linearization.linearize`) or a Diagram / Simulator with
the arguments of ``linearize`` (``inputs``, ``outputs``, ``loop_break``,
``operating_point``, ``period``, ...), and returns a dataclass of numpy arrays
and floats whose ``plot()`` draws it with python-control's own plotting
(``bode_plot``, ``pole_zero_plot``).

Frequencies are in Hz (``*_hz``) and rad/s (``omega``, ``*_rad_s``); phases in
degrees; gains as ratios and in dB. A discrete system's response is
``C (z I - A)^-1 B + D`` at ``z = exp(j omega dt)`` up to the Nyquist frequency
``pi / dt``, evaluated through a complex Schur form of ``A`` (stable for the
long delay lines of moving averages, whose ``A`` is nilpotent).

Margins follow ``control.stability_margins`` for a loop transfer ``L`` closed
by negative feedback: the gain margin ``1 / |L|`` at a phase crossover (``L``
real and negative), the phase margin ``angle(L) + 180`` deg at a gain crossover
(``|L| = 1``), the stability margin ``min |1 + L|``. With several crossovers the
reported margin is the one nearest to instability (gain margin nearest to 1 in
dB, phase margin smallest in magnitude), as python-control reports it; all of
them are kept in ``all_gain_margins`` etc. Crossovers are bracketed on a
logarithmic grid of ``points`` frequencies between ``1e-6`` times Nyquist and
Nyquist (for a continuous system, three decades beyond its poles on either
side) and refined by Brent's method on the exact response.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from ..errors import DiagramError

__all__ = ["FrequencyResponse", "Margins", "Poles", "frequency_response", "margins", "poles", "evaluate"]


def _system(target, inputs=None, outputs=None, **linearize_kw):
    if isinstance(target, control.LTI):
        if inputs is not None or outputs is not None or linearize_kw:
            raise DiagramError("a python-control system takes no inputs/outputs/linearize arguments; index it instead")
        return target if isinstance(target, control.StateSpace) else control.ss(target)
    from .linearization import linearize

    return linearize(target, inputs, outputs, **linearize_kw)


class _Evaluator:
    """``G(omega)`` of a state space at many frequencies through a complex Schur form."""

    def __init__(self, sys: control.StateSpace):
        self.sys = sys
        A, B, C, D = (np.asarray(m, dtype=np.float64) for m in (sys.A, sys.B, sys.C, sys.D))
        self.n = A.shape[0]
        if self.n:
            T, Z = scipy.linalg.schur(A, output="complex")
            self.T, self.CZ, self.ZB = T, C @ Z, Z.conj().T @ B
        self.D = D
        self.dt = sys.dt

    def point(self, omega: float) -> complex:
        s = np.exp(1j * omega * self.dt) if self.dt else 1j * omega
        if not self.n:
            return self.D.astype(complex)
        M = s * np.eye(self.n) - self.T
        X = scipy.linalg.solve_triangular(M, self.ZB, check_finite=False)
        return self.CZ @ X + self.D

    def __call__(self, omega) -> np.ndarray:
        """The response at every frequency of ``omega``: back substitution vectorized over frequency."""
        omega = np.atleast_1d(np.asarray(omega, dtype=np.float64))
        s = np.exp(1j * omega * self.dt) if self.dt else 1j * omega
        out = np.broadcast_to(self.D[:, :, None], self.D.shape + (omega.size,)).astype(complex)
        if not self.n:
            return out
        n, T = self.n, self.T
        X = np.empty((n, self.ZB.shape[1], omega.size), dtype=complex)
        for i in range(n - 1, -1, -1):
            acc = self.ZB[i][:, None] + np.einsum("j,jkf->kf", T[i, i + 1:], X[i + 1:])
            X[i] = acc / (s - T[i, i])[None, :]
        return out + np.einsum("oi,ikf->okf", self.CZ, X)


def evaluate(sys, omega) -> np.ndarray:
    """The complex response of ``sys`` (any python-control LTI) at ``omega`` rad/s, shape (outputs, inputs, n)."""
    return _Evaluator(sys if isinstance(sys, control.StateSpace) else control.ss(sys))(omega)


def _default_omega(sys, points: int) -> np.ndarray:
    """``points`` log-spaced frequencies (rad/s): 1e-6 of Nyquist to Nyquist, or around a continuous system's poles."""
    if sys.dt:
        nyquist = np.pi / sys.dt
        return nyquist * np.logspace(-6, 0, points)
    mags = np.abs(np.linalg.eigvals(np.asarray(sys.A, dtype=np.float64))) if sys.nstates else np.zeros(0)
    mags = mags[mags > 0]
    lo, hi = (mags.min() / 1e3, mags.max() * 1e3) if mags.size else (1e-3, 1e3)
    return np.logspace(np.log10(lo), np.log10(hi), points)


@dataclass
class FrequencyResponse:
    """The response of a linear model at ``omega`` (rad/s); ``response[i, j, n]`` from input j to output i."""

    omega: np.ndarray
    response: np.ndarray
    inputs: list[str]
    outputs: list[str]
    dt: float
    system: control.StateSpace

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega / (2.0 * np.pi)

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    @property
    def magnitude_db(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """Phase, unwrapped along frequency, in degrees."""
        return np.degrees(np.unwrap(np.angle(self.response), axis=-1))

    def plot(self, **kw):
        """``control.bode_plot`` of the model at these frequencies: magnitude in dB, phase in deg, frequency in Hz.

        Keywords go to ``control.bode_plot``; returns its ``ControlPlot`` (``.axes[0, 0]``: magnitude).
        """
        from .loop_charts import new_figure

        kw.setdefault("Hz", True)
        kw.setdefault("dB", True)
        new_figure(kw)
        return control.bode_plot(self.system, self.omega, **kw)


def frequency_response(target, inputs=None, outputs=None, omega=None, *, points: int = 2000, **linearize_kw):
    """The frequency response of ``target`` between ports (or of a python-control system).

    omega: frequencies in rad/s (default: ``points`` log-spaced up to Nyquist).
    """
    sys = _system(target, inputs, outputs, **linearize_kw)
    w = _default_omega(sys, points) if omega is None else np.atleast_1d(np.asarray(omega, dtype=np.float64))
    return FrequencyResponse(w, _Evaluator(sys)(w), list(sys.input_labels), list(sys.output_labels), sys.dt, sys)


@dataclass
class Margins:
    """Stability margins of a SISO loop transfer ``L`` under negative feedback (module docstring).

    gain_margin: ratio (inf when the phase never crosses -180 deg); gain_margin_db in dB.
    phase_margin_deg: degrees (inf when |L| never crosses 1).
    phase_crossover_hz: where the gain margin is measured (phase = -180 deg), Hz.
    gain_crossover_hz: where the phase margin is measured (|L| = 1), Hz.
    stability_margin: min |1 + L|, at stability_margin_hz.
    stable: whether the closed loop ``L / (1 + L)`` has all its poles inside the unit circle
        (left half plane when continuous).
    all_*: every crossover found, sorted by frequency.
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_hz: float
    gain_crossover_hz: float
    stability_margin: float
    stability_margin_hz: float
    stable: bool
    all_gain_margins: np.ndarray
    all_phase_crossovers_hz: np.ndarray
    all_phase_margins_deg: np.ndarray
    all_gain_crossovers_hz: np.ndarray
    system: control.StateSpace

    def as_tuple(self):
        """``(gm, pm, sm, wpc, wgc, wms)`` like ``control.stability_margins`` (frequencies in rad/s)."""
        two_pi = 2.0 * np.pi
        return (self.gain_margin, self.phase_margin_deg, self.stability_margin,
                self.phase_crossover_hz * two_pi, self.gain_crossover_hz * two_pi, self.stability_margin_hz * two_pi)

    def plot(self, frequency_hz=None, **kw):
        """Bode plot of the loop transfer (``control.bode_plot``) with these margins marked.

        Magnitude in dB on a dB axis, phase in degrees, frequency in Hz. The gain margin is a
        vertical segment from 0 dB down to ``-gain_margin_db`` at the phase crossover, the phase
        margin one from -180 deg (or the -180 + 360 n deg the drawn phase crosses) to
        ``-180 + phase_margin_deg`` at the gain crossover; the title gives both in dB and deg,
        the crossovers in Hz. The marks are these margins (the nearest to instability), not
        python-control's own choice among several crossovers.

        frequency_hz: the frequencies to draw, in Hz (default: ``all_*`` crossovers within a
        python-control range up to Nyquist). Other keywords go to ``control.bode_plot``
        (``dB`` and ``Hz`` are fixed). Returns its ``ControlPlot``.
        """
        from .loop_charts import mark_margins, new_figure

        for fixed, wanted in (("dB", True), ("Hz", True), ("display_margins", False)):
            if fixed in kw and bool(kw.pop(fixed)) != wanted:
                raise DiagramError(f"Margins.plot draws dB over Hz with its own margin marks; drop {fixed}=")
        omega = None if frequency_hz is None else 2.0 * np.pi * np.asarray(frequency_hz, dtype=np.float64)
        new_figure(kw)
        cplt = control.bode_plot(self.system, omega, dB=True, Hz=True, **kw)
        mark_margins(cplt, self)
        return cplt

    def nichols_plot(self, frequency_hz=None, **kw):
        """``control.nichols_plot`` of the loop transfer (open-loop dB against phase in deg, with its grid)."""
        from .loop_charts import nichols

        return nichols(self.system, frequency_hz, **kw)

    def nyquist_plot(self, frequency_hz=None, **kw):
        """``control.nyquist_plot`` of the loop transfer (real against imaginary part, -1 marked)."""
        from .loop_charts import nyquist

        return nyquist(self.system, frequency_hz, **kw)


def _crossings(f, grid: np.ndarray, values: np.ndarray, keep=None) -> np.ndarray:
    """Roots of ``f`` bracketed by sign changes of ``values = f(grid)``, refined by Brent's method."""
    found = []
    for i in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0):
        a, b = grid[i], grid[i + 1]
        fa, fb = f(a), f(b)
        if fa == 0.0:
            w = a
        elif fb == 0.0:
            w = b
        elif np.sign(fa) == np.sign(fb):
            continue
        else:
            w = scipy.optimize.brentq(f, a, b, xtol=1e-14 * b, rtol=4 * np.finfo(float).eps, maxiter=200)
        if keep is None or keep(w):
            found.append(w)
    return np.unique(np.array(found))


def margins(target, inputs=None, outputs=None, *, points: int = 3000, **linearize_kw) -> Margins:
    """Gain, phase and stability margins of a SISO loop transfer (module docstring).

    ``target`` is a python-control system (the loop transfer), or a Diagram/Simulator
    with ``loop_break=`` (and any other ``linearize`` argument).
    """
    sys = _system(target, inputs, outputs, **linearize_kw)
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise DiagramError(
            f"margins need a SISO loop transfer; got {sys.noutputs} outputs x {sys.ninputs} inputs "
            f"({list(sys.output_labels)} from {list(sys.input_labels)}): break the loop at a port of width 1"
        )
    ev = _Evaluator(sys)

    def L(w):
        return complex(ev.point(w)[0, 0])

    grid = _default_omega(sys, points)
    if sys.dt:
        grid[-1] = np.pi / sys.dt
    Lg = ev(grid)[0, 0]
    wpc = _crossings(lambda w: np.angle(-L(w)), grid, np.angle(-Lg), keep=lambda w: L(w).real <= 0)
    wgc = _crossings(lambda w: abs(L(w)) - 1.0, grid, np.abs(Lg) - 1.0)
    if sys.dt and Lg[-1].real < 0 and abs(Lg[-1].imag) <= 1e-9 * abs(Lg[-1]) and \
            (wpc.size == 0 or wpc[-1] < grid[-1] * (1 - 1e-9)):
        wpc = np.append(wpc, grid[-1])
    with np.errstate(divide="ignore"):
        gms = np.array([1.0 / abs(L(w)) for w in wpc])
    pms = np.array([np.remainder(np.degrees(np.angle(L(w))), 360.0) - 180.0 for w in wgc])
    dist = np.abs(1.0 + Lg)
    i = int(np.argmin(dist))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = scipy.optimize.minimize_scalar(lambda w: abs(1.0 + L(w)), bounds=(lo, hi), method="bounded",
                                         options={"xatol": 1e-12 * hi})
    wsm = res.x if res.fun < dist[i] else grid[i]
    if gms.size:
        with np.errstate(divide="ignore"):
            j = int(np.argmin(np.abs(np.log(gms))))
        gm, wg = float(gms[j]), float(wpc[j])
    else:
        gm, wg = np.inf, np.nan
    if pms.size:
        j = int(np.argmin(np.abs(pms)))
        pm, wp = float(pms[j]), float(wgc[j])
    else:
        pm, wp = np.inf, np.nan
    closed = control.feedback(sys, 1)
    eig = np.linalg.eigvals(closed.A) if closed.nstates else np.zeros(0)
    stable = bool(np.all(np.abs(eig) < 1.0)) if sys.dt else bool(np.all(eig.real < 0.0))
    two_pi = 2.0 * np.pi
    gm_db = 20.0 * np.log10(gm) if np.isfinite(gm) else np.inf
    return Margins(
        gain_margin=gm, gain_margin_db=float(gm_db), phase_margin_deg=pm,
        phase_crossover_hz=wg / two_pi, gain_crossover_hz=wp / two_pi,
        stability_margin=float(abs(1.0 + L(wsm))), stability_margin_hz=float(wsm / two_pi), stable=stable,
        all_gain_margins=gms, all_phase_crossovers_hz=wpc / two_pi,
        all_phase_margins_deg=pms, all_gain_crossovers_hz=wgc / two_pi, system=sys,
    )


@dataclass
class Poles:
    """Poles of a linear model: ``z`` in the z-plane (discrete) with their s-plane equivalents.

    s: ``log(z) / dt`` (rad/s) for a discrete model, the poles themselves for a continuous one.
    frequency_hz: ``|s| / (2 pi)``; damping: ``-Re(s) / |s|`` (1 for a real stable pole).
    spectral_radius: ``max |z|`` (discrete) or ``max Re(s)`` (continuous).
    stable: all ``|z| < 1`` (or ``Re(s) < 0``). states: the model's state names.
    """

    z: np.ndarray
    s: np.ndarray
    frequency_hz: np.ndarray
    damping: np.ndarray
    spectral_radius: float
    stable: bool
    dt: float
    states: list[str]
    system: control.StateSpace

    def plot(self, **kw):
        """``control.pole_zero_plot`` of the model (in a figure of its own unless ``ax=`` is given)."""
        from .loop_charts import new_figure

        new_figure(kw)
        return control.pole_zero_plot(self.system, **kw)


def poles(target, inputs=None, outputs=None, **linearize_kw) -> Poles:
    """Poles of ``target`` between ports (closed loops closed; ``loop_break`` for the open loop)."""
    sys = _system(target, inputs, outputs, **linearize_kw)
    p = np.linalg.eigvals(np.asarray(sys.A, dtype=np.float64)) if sys.nstates else np.zeros(0, dtype=complex)
    p = p[np.argsort(-np.abs(p), kind="stable")]
    if sys.dt:
        with np.errstate(divide="ignore"):
            s = np.log(p.astype(complex)) / sys.dt
        radius = float(np.abs(p).max(initial=0.0))
        stable = bool(np.all(np.abs(p) < 1.0))
    else:
        s = p.astype(complex)
        radius = float(s.real.max(initial=-np.inf))
        stable = bool(np.all(s.real < 0.0))
    mag = np.abs(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        damping = np.where(mag > 0, -s.real / np.where(mag > 0, mag, 1.0), 1.0)
    return Poles(p.astype(complex), s, mag / (2.0 * np.pi), damping, radius, stable, sys.dt,
                 list(sys.state_labels), sys)
