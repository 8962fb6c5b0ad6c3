"""Disk margins of a SISO loop: the largest disk of simultaneous gain and phase change it tolerates.

For the loop transfer ``L`` at a point (``linearize(d, loop_break=at)``) and the skew
``sigma``, the disk margin at a frequency is ``alpha(omega) = 1 / |S + (sigma - 1) / 2|``
with ``S = 1 / (1 + L)`` (Seiler, Packard and Gahinet, "An introduction to disk margins",
IEEE Control Systems 2020, eq. 7; python-control's ``disk_margins``). ``sigma = 0`` is the
balanced disk (``S - T`` / 2), ``1`` the disk of ``S``, ``-1`` of ``T``. The loop stays stable
for every gain ``f`` in the disk ``D(alpha, sigma)``; its real-axis ends are the gain margins

    gamma_min = (1 - alpha (1 - sigma) / 2) / (1 + alpha (1 + sigma) / 2),
    gamma_max = (1 + alpha (1 - sigma) / 2) / (1 - alpha (1 + sigma) / 2)   (inf when alpha (1 + sigma) >= 2),

and the phase margin is ``arccos((1 + gamma_min gamma_max) / (gamma_min + gamma_max))``
(90 deg when ``gamma_max`` is infinite). The reported margins are at the smallest
``alpha`` over the frequency grid, refined by a bounded scalar search between the grid
neighbours of the smallest sample (so ``alpha`` is at most the grid's minimum).

Default grid: 3000 frequencies log-spaced from 1e-6 of Nyquist to Nyquist (``pi / dt``),
the grid of :func:`~palpate.diagrams.analysis.response.margins`; a continuous-time ``L``
spans three decades beyond its poles on either side. ``omega=`` (rad/s) replaces it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np
import scipy.optimize

from ..errors import DiagramError
from .response import _default_omega, _Evaluator

__all__ = ["DiskMargins", "disk_margins", "DISK_GRID_POINTS"]

DISK_GRID_POINTS = 3000
"""Frequencies of the default grid of :func:`disk_margins` (log-spaced, 1e-6 of Nyquist to Nyquist)."""


@dataclass
class DiskMargins:
    """Disk margins of a SISO loop transfer (module docstring).

    alpha: the disk margin (size of the disk, no unit). skew: sigma.
    gain_margin_db: (lower, upper), the disk's real-axis ends in dB (lower <= 0 <= upper; upper inf
        when the disk reaches infinity). phase_margin_deg: degrees.
    frequency_hz: where alpha is smallest, Hz. omega (rad/s), alpha_curve: the grid and alpha there.
    system: the loop transfer L.
    """

    alpha: float
    skew: float
    gain_margin_db: tuple[float, float]
    phase_margin_deg: float
    frequency_hz: float
    omega: np.ndarray = field(repr=False)
    alpha_curve: np.ndarray = field(repr=False)
    system: control.StateSpace = field(repr=False)


def _disk_gains(alpha: float, skew: float) -> tuple[float, float, float]:
    """``(gamma_min, gamma_max, phase margin in deg)`` of the disk (module docstring)."""
    gmin = (1.0 - 0.5 * alpha * (1.0 - skew)) / (1.0 + 0.5 * alpha * (1.0 + skew))
    below = 1.0 - 0.5 * alpha * (1.0 + skew)
    gmax = (1.0 + 0.5 * alpha * (1.0 - skew)) / below if below > 0.0 else np.inf
    if not np.isfinite(gmax):
        return gmin, gmax, 90.0
    c = (1.0 + gmin * gmax) / (gmin + gmax)
    return gmin, gmax, float(np.degrees(np.arccos(c))) if abs(c) < 1.0 else np.inf


def disk_margins(target, at: str | None = None, skew: float = 0.0, omega=None, **linearize_kw) -> DiskMargins:
    """Disk margins at ``at`` (a Diagram or Simulator, cut there) or of a SISO python-control loop transfer.

    skew: sigma, a real number (0 balanced; 1 the disk of S; -1 of T).
    omega: the frequency grid, rad/s (default: :data:`DISK_GRID_POINTS` log-spaced from 1e-6 of
        Nyquist to Nyquist). linearize_kw: ``operating_point``, ``period``, ... as for ``linearize``.
    """
    if isinstance(target, control.LTI):
        if at is not None or linearize_kw:
            raise DiagramError("a python-control loop transfer takes no `at` or linearize arguments")
        L = target if isinstance(target, control.StateSpace) else control.ss(target)
    else:
        from .linearization import linearize

        if not isinstance(at, str):
            raise DiagramError(f"disk_margins needs at= one port name like 'pid.u' to cut the loop at, got {at!r}")
        L = linearize(target, loop_break=at, **linearize_kw)
    if L.ninputs != 1 or L.noutputs != 1:
        raise DiagramError(
            f"disk_margins are SISO here; the loop at {at!r} has {L.noutputs} outputs x {L.ninputs} inputs: "
            "break it at a port of width 1")
    try:
        skew = float(skew)
    except (TypeError, ValueError):
        raise DiagramError(f"skew must be a real number, got {skew!r}") from None
    if not np.isfinite(skew):
        raise DiagramError(f"skew must be a finite real number, got {skew!r}")
    if omega is None:
        grid = _default_omega(L, DISK_GRID_POINTS)
        if L.dt:
            grid[-1] = np.pi / L.dt
    else:
        grid = np.atleast_1d(np.asarray(omega, dtype=np.float64))
        if grid.ndim != 1 or grid.size == 0 or not np.all(np.isfinite(grid)) or np.any(grid < 0):
            raise DiagramError(f"omega must be a 1-D array of non-negative frequencies in rad/s, got {omega!r}")
        grid = np.sort(grid)
    ev = _Evaluator(L)

    def alpha(w):
        S = 1.0 / (1.0 + ev(w)[0, 0])
        with np.errstate(divide="ignore"):
            return 1.0 / np.abs(S + 0.5 * (skew - 1.0))

    curve = alpha(grid)
    i = int(np.argmin(curve))
    w, a = grid[i], float(curve[i])
    if grid.size > 1:
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        res = scipy.optimize.minimize_scalar(lambda v: float(alpha(v)[0]), bounds=(lo, hi), method="bounded",
                                             options={"xatol": 1e-12 * max(hi, 1e-300)})
        if res.fun < a:
            w, a = float(res.x), float(res.fun)
    gmin, gmax, pm = _disk_gains(a, skew)
    with np.errstate(divide="ignore"):
        gm = (float(20.0 * np.log10(gmin)) if gmin > 0 else -np.inf, float(20.0 * np.log10(gmax)))
    return DiskMargins(alpha=a, skew=skew, gain_margin_db=gm, phase_margin_deg=pm, frequency_hz=float(w / (2 * np.pi)),
                       omega=grid, alpha_curve=curve, system=L)
