"""The one set of argument checks of blocks, plants and the engine.

Every check takes the field as the user spells it (``"PID kp"``, ``"step_min"``,
``"Sine frequency"``), the value, and what is expected; it returns the value
converted (a Python ``float`` or ``int``, or a float64 array) or raises a
``ValueError`` in one style::

    <field> must be <expected>, got <value!r>

Scalars are accepted as Python numbers, numpy scalars, 0-d arrays and one-element
arrays; ``bool`` is never a number here, and neither is a string. ``None`` is
reported as ``got None`` (never as "contains NaN"). Arrays in messages are
shown as lists when small, by shape and first non-finite index otherwise.

Scalars: :func:`real`, :func:`finite`, :func:`positive`, :func:`non_negative`,
:func:`in_range`. Integers: :func:`integer`, :func:`count`. Arrays:
:func:`float_array`, :func:`finite_array`, :func:`finite_or_inf`, :func:`per_axis`,
:func:`vector3`, :func:`symmetric_positive_definite`,
:func:`symmetric_positive_semidefinite`, :func:`symmetric_matrix`, :func:`limits`. Points:
:func:`within_rectangle`. Others:
:func:`one_of`, :func:`identifier`, :func:`callable_`, :func:`width`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

import numpy as np

__all__ = [
    "MAX_WIDTH", "show", "real", "finite", "positive", "non_negative", "in_range", "integer", "count",
    "float_array", "finite_array", "finite_or_inf", "per_axis", "vector3", "symmetric_positive_definite",
    "symmetric_positive_semidefinite", "symmetric_matrix", "limits", "within_rectangle", "one_of", "identifier",
    "callable_", "width",
]

MAX_WIDTH = 2**24
"""The widest port a block may declare (16,777,216 values, 128 MiB of float64 per signal)."""

_SHOWN = 8


def show(value) -> str:
    """``value`` as messages print it: ``repr`` of scalars, a list of a small array, the shape of a large one."""
    if isinstance(value, np.ndarray):
        if value.ndim == 0:
            return repr(value.item())
        if value.size <= _SHOWN:
            return repr(value.tolist())
        return f"an array of shape {value.shape}"
    if isinstance(value, np.generic):
        return repr(value.item())
    if isinstance(value, (list, tuple)) and len(value) > _SHOWN:
        return f"a {type(value).__name__} of {len(value)} entries"
    return repr(value)


def _fail(field: str, expected: str, value, detail: str = "") -> ValueError:
    return ValueError(f"{field} must be {expected}, got {show(value)}{detail}")


def _is_textual(value) -> bool:
    return isinstance(value, (str, bytes)) or (isinstance(value, np.ndarray) and value.dtype.kind in "SUO")


# -- scalars ---------------------------------------------------------------------------


def real(field: str, value, *, expected: str = "a number") -> float:
    """``value`` as a float (infinities allowed, NaN refused)."""
    v = _scalar(field, value, expected)
    if math.isnan(v):
        raise _fail(field, expected, value)
    return v


def _scalar(field: str, value, expected: str) -> float:
    if value is None or isinstance(value, (bool, np.bool_)) or _is_textual(value):
        raise _fail(field, expected, value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, (np.ndarray, np.generic)):
        if value.dtype.kind not in "iuf" or value.size != 1:
            raise _fail(field, expected, value)
        return float(value.reshape(-1)[0])
    raise _fail(field, expected, value)


def finite(field: str, value) -> float:
    """``value`` as a finite float."""
    v = _scalar(field, value, "a finite number")
    if not math.isfinite(v):
        raise _fail(field, "a finite number", value)
    return v


def positive(field: str, value, *, allow_inf: bool = False) -> float:
    """``value`` as a float > 0 (finite unless ``allow_inf``)."""
    expected = "a positive number" if allow_inf else "a positive finite number"
    v = _scalar(field, value, expected)
    if not (v > 0 and (allow_inf or math.isfinite(v))):
        raise _fail(field, expected, value)
    return v


def non_negative(field: str, value, *, allow_inf: bool = False) -> float:
    """``value`` as a float >= 0 (finite unless ``allow_inf``)."""
    expected = "a non-negative number" if allow_inf else "a non-negative finite number"
    v = _scalar(field, value, expected)
    if not (v >= 0 and (allow_inf or math.isfinite(v))):
        raise _fail(field, expected, value)
    return v


def in_range(field: str, value, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
             hi_open: bool = False, unit: str = "") -> float:
    """``value`` as a finite float in the interval from ``lo`` to ``hi`` (each end closed unless ``*_open``)."""
    interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    expected = f"a finite number in {interval}{' ' + unit if unit else ''}"
    v = _scalar(field, value, expected)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise _fail(field, expected, value)
    return v


# -- integers --------------------------------------------------------------------------


def integer(field: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int (Python or numpy integer; bool and integral floats refused) in ``[lo, hi]``."""
    if lo is not None and hi is not None:
        expected = f"an integer from {lo} to {hi}"
    elif lo is not None:
        expected = f"an integer >= {lo}"
    elif hi is not None:
        expected = f"an integer <= {hi}"
    else:
        expected = "an integer"
    v = value
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v[()]
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Integral, np.integer)):
        raise _fail(field, expected, value)
    v = int(v)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise _fail(field, expected, value)
    return v


def count(field: str, value, minimum: int = 1, maximum: int | None = None) -> int:
    """A number of things: an integer >= ``minimum`` (default 1; give 0 for "none allowed")."""
    return integer(field, value, minimum, maximum)


# -- arrays ----------------------------------------------------------------------------


def float_array(field: str, value, shape=None, *, allow_nan: bool = False, allow_inf: bool = True,
                broadcast: bool = False, expected: str | None = None) -> np.ndarray:
    """``value`` as a new float64 array.

    shape: the required shape (a tuple; ``None`` for any); ``broadcast=True`` fills it from
    one value. NaN is refused unless ``allow_nan``, infinities unless ``allow_inf``.
    ``expected`` replaces the description in every message (for callers that take several forms).
    Messages: "must be numeric", "must have shape (n,)", "must be without NaN" (naming
    "contains NaN at index ..."), "must be finite" (naming the infinity's index).
    """
    if value is None or _is_textual(value):
        raise _fail(field, expected or "numeric", value)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise _fail(field, expected or "numeric", value) from exc
    if shape is not None:
        shape = tuple(int(s) for s in shape)
        if arr.shape != shape:
            if broadcast and arr.size == 1:
                arr = np.full(shape, float(arr.reshape(-1)[0]))
            else:
                if expected:
                    raise _fail(field, expected, value, f" (shape {arr.shape})")
                raise ValueError(f"{field} must have shape {shape}, got {show(value)} (shape {arr.shape})")
    if not allow_nan:
        bad = np.isnan(arr)
        if bad.any():
            raise _fail(field, expected or "numbers without NaN", value, f" (contains NaN{_index(bad)})")
    if not allow_inf:
        bad = np.isinf(arr)
        if bad.any():
            raise _fail(field, expected or "finite", value, f" (an infinity{_index(bad)})")
    return arr


def _index(bad: np.ndarray) -> str:
    at = tuple(int(i) for i in np.argwhere(bad)[0])
    return f" at index {at}" if at else ""


def finite_array(field: str, value, shape=None, *, broadcast: bool = False) -> np.ndarray:
    """``value`` as a float64 array of finite numbers (``shape`` as in :func:`float_array`)."""
    return float_array(field, value, shape, allow_inf=False, broadcast=broadcast)


def finite_or_inf(field: str, value, shape=None, *, broadcast: bool = False) -> np.ndarray:
    """``value`` as a float64 array without NaN (infinities allowed: limits where inf means none)."""
    return float_array(field, value, shape, allow_inf=True, broadcast=broadcast)


def positive_array(field: str, value, shape=None) -> np.ndarray:
    """``value`` as a float64 array of finite numbers, every one > 0 (``shape`` as in :func:`float_array`)."""
    arr = finite_array(field, value, shape)
    if not np.all(arr > 0):
        raise _fail(field, "positive and finite", value)
    return arr


def derived_finite(field: str, what: str, value) -> np.ndarray:
    """A coefficient computed from ``field`` (``what``: its name and unit) as a float64 array, if finite.

    For parameters that are finite themselves but whose derived coefficients overflow
    (a frequency of 1e308 times 2 pi): "``field`` must give a finite ``what``, got ...".
    """
    arr = np.asarray(value, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"{field} must give a finite {what}, got {show(arr)}")
    return arr


def matrix(field: str, value, n: int, *, scalar: bool = False) -> np.ndarray:
    """A finite (n, n) float64 matrix, a new array; ``scalar``: a number s means s I (isotropic)."""
    expected = f"{'a scalar (isotropic) or ' if scalar else ''}a finite ({n}, {n}) matrix"
    arr = finite_array(field, value)
    if arr.ndim == 0 and scalar:
        return float(arr) * np.eye(n)
    if arr.shape != (n, n):
        raise _fail(field, expected, value, f" (shape {arr.shape})")
    return arr


def per_axis(field: str, value, n: int = 3, *, minimum: float | None = None, strict: bool = True,
             allow_inf: bool = False) -> np.ndarray:
    """A scalar (the same on every axis) or ``n`` values, as an (n,) float64 array.

    ``minimum``: every value must exceed it (``strict``) or reach it; e.g. ``minimum=0``
    for positive gains. Finite unless ``allow_inf``.
    """
    bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"
    kind = "numbers" if allow_inf else "finite numbers"
    expected = f"a scalar or {n} {kind}{bound}"
    arr = float_array(field, value, allow_inf=allow_inf, expected=expected)
    arr = arr.reshape(-1)
    if arr.size == 1:
        arr = np.full(n, arr[0])
    if arr.size != n:
        raise _fail(field, expected, value)
    if minimum is not None and not (np.all(arr > minimum) if strict else np.all(arr >= minimum)):
        raise _fail(field, expected, value)
    return arr


def vector3(field: str, value, *, nonzero: bool = False, unit: bool = False) -> np.ndarray:
    """Three finite numbers as a (3,) float64 array; ``unit=True`` normalizes (and requires nonzero)."""
    expected = "3 finite numbers" + (" (a nonzero direction)" if nonzero or unit else "")
    arr = float_array(field, value, allow_inf=False, expected=expected).reshape(-1)
    if arr.size != 3:
        raise _fail(field, expected, value)
    if nonzero or unit:
        norm = float(np.linalg.norm(arr))
        if not norm > 0:
            raise _fail(field, expected, value)
        if unit:
            arr = arr / norm
    return arr


def symmetric_positive_definite(field: str, value, n: int | None = None, *, semi: bool = False,
                                scalar: bool = True, diagonal: bool = True, tol: float = 0.0) -> np.ndarray:
    """An (n, n) symmetric positive definite (or semi-definite, ``semi=True``) float64 matrix.

    ``scalar``: a scalar s means s I (needs ``n``); ``diagonal``: an (n,) vector means its
    diagonal matrix. Symmetry is to ``tol`` relative to the largest entry (0: exact).
    """
    kind = "semi-definite" if semi else "definite"
    size = f"({n}, {n}) " if n is not None else "square "
    forms = [f"a {size}symmetric positive {kind} matrix"]
    if diagonal and n is not None:
        forms.insert(0, f"its diagonal ({n},)")
    if scalar and n is not None:
        forms.insert(0, "a scalar")
    expected = forms[0] if len(forms) == 1 else ", ".join(forms[:-1]) + " or " + forms[-1]
    arr = float_array(field, value, allow_inf=False, expected=expected)
    if arr.ndim == 0 and scalar and n is not None:
        arr = float(arr) * np.eye(n)
    elif arr.ndim == 1 and diagonal and n is not None and arr.shape == (n,):
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or (n is not None and arr.shape != (n, n)):
        raise _fail(field, expected, value, f" (shape {arr.shape})")
    scale = float(np.abs(arr).max()) if arr.size else 0.0
    if np.abs(arr - arr.T).max(initial=0.0) > tol * scale:
        raise _fail(field, expected, value, " (not symmetric)")
    if arr.size:
        if semi:
            low = float(np.linalg.eigvalsh(arr).min())
            if low < -1e-12 * max(scale, 1e-300):
                raise _fail(field, expected, value, f" (smallest eigenvalue {low:g})")
        else:
            try:
                np.linalg.cholesky(arr)
            except np.linalg.LinAlgError:
                low = float(np.linalg.eigvalsh(0.5 * (arr + arr.T)).min())
                raise _fail(field, expected, value, f" (smallest eigenvalue {low:g})") from None
    return arr


def symmetric_positive_semidefinite(field: str, value, n: int | None = None, **options) -> np.ndarray:
    """:func:`symmetric_positive_definite` with ``semi=True``."""
    return symmetric_positive_definite(field, value, n, semi=True, **options)


def symmetric_matrix(field: str, value, n: int, *, tol: float = 0.0, scalar: bool = False) -> np.ndarray:
    """A finite symmetric (n, n) float64 matrix (no definiteness asked); ``scalar``: s means s I.

    Symmetry is to ``tol`` relative to the largest entry (0: exact); the message gives
    the largest asymmetry.
    """
    expected = f"{'a scalar or ' if scalar else ''}a finite symmetric ({n}, {n}) matrix"
    arr = float_array(field, value, allow_inf=False, expected=expected)
    if arr.ndim == 0 and scalar:
        arr = float(arr) * np.eye(n)
    if arr.shape != (n, n):
        raise _fail(field, expected, value, f" (shape {arr.shape})")
    scale = float(np.abs(arr).max())
    gap = float(np.abs(arr - arr.T).max())
    if gap > tol * scale:
        bound = f" > {tol:g} max |A|" if tol else ""
        raise _fail(field, expected, value, f" (not symmetric: max |A - A.T| = {gap:g}{bound})")
    return arr


def limits(owner: str, lower, upper, width: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds broadcast to ``width`` channels, as two (width,) float64 arrays.

    -inf / +inf mean no bound; a lower bound of +inf or an upper bound of -inf (which
    leave nothing to clip to) is refused, and so is ``lower > upper`` in any channel.
    Fields are named ``"<owner> lower"`` and ``"<owner> upper"``.
    """
    lo = np.broadcast_to(np.ravel(np.asarray(lower, dtype=np.float64)), width).astype(np.float64)
    hi = np.broadcast_to(np.ravel(np.asarray(upper, dtype=np.float64)), width).astype(np.float64)
    for name, bound, infinity in (("lower", lo, np.inf), ("upper", hi, -np.inf)):
        at = np.flatnonzero(bound == infinity)
        if at.size:
            raise ValueError(f"{owner} {name} must not be {infinity}, got {name}[{int(at[0])}] = {infinity} "
                             "(use -inf for no lower bound, +inf for no upper bound)")
    bad = np.flatnonzero(lo > hi)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{owner} lower must not exceed upper: lower[{i}] = {lo[i]} > upper[{i}] = {hi[i]}"
                         + (f" (and {bad.size - 1} more)" if bad.size > 1 else ""))
    return lo, hi


# -- points ----------------------------------------------------------------------------

RECTANGLE_TOLERANCE = 1e-9
"""How far past an edge a point still counts as on :func:`within_rectangle`'s rectangle, as a fraction of
the rectangle's extent along that axis (the rounding of coordinates computed from the edges)."""


def within_rectangle(field: str, x, y, bounds, *, what: str, unit: str = "m", rel_tol: float = RECTANGLE_TOLERANCE,
                     note: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Points ``(x, y)``, broadcast together as two float64 arrays, if every one lies in ``bounds``.

    ``bounds`` = (x_min, x_max, y_min, y_max), in ``unit``, is the closed rectangle of ``what``
    (e.g. "the HeightMap's grid"); a point past an edge by at most ``rel_tol`` times the
    rectangle's extent along that axis counts as on the edge. Python and numpy scalars and
    arrays alike; NaN lies outside. Otherwise a ValueError naming the first point outside (in
    C order, with its index in an array) and the rectangle::

        <field> must lie inside <what>, x in [x_min, x_max] <unit> and y in [y_min, y_max] <unit>,
        got (x, y) <unit>[ at index (i, ...)][ (<note>)]
    """
    px = float_array(f"{field} x", x, allow_nan=True)
    py = float_array(f"{field} y", y, allow_nan=True)
    try:
        px, py = np.broadcast_arrays(px, py)
    except ValueError:
        raise ValueError(f"{field} x and y must broadcast together, got shapes {px.shape} and {py.shape}") from None
    x0, x1, y0, y1 = (float(b) for b in bounds)
    tx, ty = rel_tol * (x1 - x0), rel_tol * (y1 - y0)
    inside = (px >= x0 - tx) & (px <= x1 + tx) & (py >= y0 - ty) & (py <= y1 + ty)
    if not inside.all():
        at = tuple(int(i) for i in np.argwhere(~inside)[0])
        where = (f" at index {at}" if at else "") + (f" ({note})" if note else "")
        raise ValueError(f"{field} must lie inside {what}, x in [{x0!r}, {x1!r}] {unit} and y in [{y0!r}, {y1!r}] "
                         f"{unit}, got ({float(px[at])!r}, {float(py[at])!r}) {unit}{where}")
    return px, py


# -- others ----------------------------------------------------------------------------


def one_of(field: str, value, choices: Iterable):
    """``value`` if it is one of ``choices`` (compared with ``==``, strings case-sensitive)."""
    options = tuple(choices)
    try:
        ok = any(value == c and type(value) is not bool for c in options)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise _fail(field, "one of " + ", ".join(repr(c) for c in options), value)
    return value


def identifier(field: str, value) -> str:
    """``value`` if it is a string usable as a Python identifier (letters, digits, _)."""
    if not isinstance(value, str) or not value.isidentifier():
        raise _fail(field, "an identifier-like string (letters, digits, _)", value)
    return value


def callable_(field: str, value):
    """``value`` if it is callable (a function, a numba dispatcher, an object with ``__call__``)."""
    if not callable(value):
        raise _fail(field, "callable (a function)", value)
    return value


def width(field: str, value, *, inherit: bool = True) -> int | None:
    """A port width: an integer from 0 to :data:`MAX_WIDTH`, or None (inherited) when ``inherit``."""
    if value is None and inherit:
        return None
    expected = f"an integer from 0 to {MAX_WIDTH}" + (" or None (inherit)" if inherit else "")
    try:
        return integer(field, value, 0, MAX_WIDTH)
    except ValueError:
        raise _fail(field, expected, value) from None
