"""Linear time-invariant blocks: discrete and continuous state spaces and transfer functions.

* :class:`DiscreteStateSpace` ``y[k] = C x[k] + D u[k]``, ``x[k+1] = A x[k] + B u[k]``
  (equals ``scipy.signal.dlsim``).
* :class:`DiscreteTransferFunction` a filter in powers of ``z^-1``, applied to each
  channel (equals ``scipy.signal.lfilter(num, den, u, axis=0)``).
* :class:`StateSpace` and :class:`TransferFunction` continuous systems, discretized
  at the block's period when the diagram is compiled (and again on ``set_param``)
  by the bilinear (Tustin) transform, optionally prewarped, or by a zero-order
  hold: the systems of ``scipy.signal.cont2discrete(..., method="bilinear"|"zoh")``
  and ``control.sample_system(..., method="tustin"|"zoh", prewarp_frequency=...)``.

Each takes, instead of its matrices or polynomials, a model as its first
argument: a python-control ``StateSpace`` or ``TransferFunction``, or a
scipy.signal ``lti`` or ``dlti`` (continuous models for the continuous blocks,
discrete ones for the discrete blocks). A discrete transfer function in powers
of z is converted to the blocks' powers of ``z^-1`` by padding the numerator at
the front to the denominator's length (:func:`z_to_inverse_powers`); a MIMO
transfer function is realized as a state space for ``DiscreteStateSpace`` or
``StateSpace``, and the transfer-function blocks (SISO, applied per channel)
refuse it with a message saying so. A discrete model's ``dt`` must equal the
block's period: a mismatch is an error when the diagram compiles (``dt=True``,
unspecified, matches any period).

State spaces share one pair of kernels (one block kind), transfer functions
another (direct form II transposed, the recursion of ``lfilter``). The kernels
read every size (states, inputs, outputs, order, channels) from their arrays'
sizes, which a compiled loop writes into its source as literals, so they run
unrolled for each block's own sizes while one kind still serves every size. A block has
direct feedthrough only where its discrete ``D`` is structurally nonzero, so a
strictly proper plant (e.g. a ZOH-discretized mass-spring-damper) closes a loop
without a delay.

``lti()`` returns the discrete ``(A, B, C, D, dt)`` with ``dt`` the block's period
in seconds (after a compile, or with ``lti(dt=base_period)``; before that a
discrete block reports ``dt=True``). For state spaces the LTI state is the
block's state ``x`` (the first ``n`` entries of its state vector; a scratch
vector for the update follows it); for transfer functions it is the filter
state ``z`` of every channel, channel by channel.
"""

from __future__ import annotations

import numbers

import numpy as np
from numba import njit
from scipy.linalg import expm

from .base import Block, StateSpaceLTI, as_float_array
from .layout import Fields
from .filters import lti_period, require_period

__all__ = ["DiscreteStateSpace", "DiscreteTransferFunction", "StateSpace", "TransferFunction", "model_state_space",
           "model_transfer_function", "z_to_inverse_powers"]

METHODS = ("bilinear", "zoh")


# -- validation --------------------------------------------------------------------------


def _matrix(owner: str, field: str, value) -> np.ndarray:
    arr = as_float_array(f"{owner} {field}", value)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise ValueError(f"{owner} {field} must be a 2-D matrix, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{owner} {field} must be finite")
    return arr


def check_state_space(owner: str, A, B, C, D=None):
    """``(A, B, C, D)`` as float64 matrices with consistent shapes, or ValueError naming the field.

    ``A`` is n x n, ``B`` n x m, ``C`` q x n, ``D`` q x m; ``D=None`` or a scalar 0 is
    zeros(q, m); a scalar ``D`` broadcasts.
    """
    A = _matrix(owner, "A", A)
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"{owner} A must be square, got shape {A.shape}")
    n = A.shape[0]
    B = _matrix(owner, "B", B)
    if B.shape[0] != n:
        raise ValueError(f"{owner} B must have {n} rows (A is {n}x{n}), got shape {B.shape}")
    C = _matrix(owner, "C", C)
    if C.shape[1] != n:
        raise ValueError(f"{owner} C must have {n} columns (A is {n}x{n}), got shape {C.shape}")
    q, m = C.shape[0], B.shape[1]
    if D is None:
        D = np.zeros((q, m))
    else:
        D0 = as_float_array(f"{owner} D", D)
        D = np.full((q, m), float(D0)) if D0.ndim == 0 else _matrix(owner, "D", D0)
    if D.shape != (q, m):
        raise ValueError(f"{owner} D must have shape {(q, m)} (C has {q} rows, B {m} columns), got {D.shape}")
    if not np.isfinite(D).all():
        raise ValueError(f"{owner} D must be finite")
    return A, B, C, D


# -- models: python-control and scipy.signal objects -------------------------------------


def _model_kind(sys) -> str | None:
    """``"control"``, ``"scipy"`` or None: whose LTI model ``sys`` is (by its class, without importing either)."""
    for cls in type(sys).__mro__:
        module = getattr(cls, "__module__", "") or ""
        if module.startswith("control.") and cls.__name__ == "LTI":
            return "control"
        if module.startswith("scipy.signal") and cls.__name__ == "LinearTimeInvariant":
            return "scipy"
    return None


def is_model(value) -> bool:
    """Whether ``value`` is a python-control ``StateSpace``/``TransferFunction`` or a scipy ``lti``/``dlti``."""
    return _model_kind(value) is not None


def _model_dt(sys, kind: str):
    """None (continuous), True (discrete, period unspecified) or the period in s."""
    dt = getattr(sys, "dt", None)
    if dt is None or dt is False:
        return None
    if dt is True:
        return True
    dt = float(dt)
    return None if dt == 0.0 else dt


def model_state_space(field: str, sys):
    """``(A, B, C, D, dt)`` of a python-control or scipy model (a MIMO transfer function is realized).

    ``dt``: None for a continuous model, True for a discrete one of unspecified
    period, else the period in seconds. ValueError naming ``field`` for anything else.
    """
    kind = _model_kind(sys)
    if kind is None:
        raise ValueError(f"{field} must be a python-control StateSpace or TransferFunction or a scipy.signal "
                         f"lti/dlti, got {type(sys).__name__}")
    if kind == "control":
        import control

        if isinstance(sys, control.StateSpace):
            mats = (sys.A, sys.B, sys.C, sys.D)
        else:
            mats = _realize_entries(control, sys)
    else:
        ss = sys.to_ss()
        mats = (ss.A, ss.B, ss.C, ss.D)
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=np.float64)) for M in mats)
    if A.size == 0:
        raise ValueError(f"{field}: the model has no states (a pure gain); use Gain")
    return A, B, C, D, _model_dt(sys, kind)


def _realize_entries(control, tf):
    """A state space of a python-control transfer function, entry by entry (no slycot needed for MIMO).

    Each entry ``G[i][j]`` is realized on its own (``control.ss`` of a SISO function);
    the states are stacked, entry ``(i, j)`` reads input ``j`` and adds to output ``i``.
    Exact, not minimal (a pole shared by entries appears once per entry).
    """
    from scipy.linalg import block_diag

    p, m = tf.noutputs, tf.ninputs
    As, Bs, Cs = [], [], []
    D = np.zeros((p, m))
    for i in range(p):
        for j in range(m):
            entry = control.ss(control.tf(tf.num[i][j], tf.den[i][j], tf.dt))
            n = entry.nstates
            As.append(np.asarray(entry.A, dtype=np.float64).reshape(n, n))
            B = np.zeros((n, m))
            B[:, j] = np.asarray(entry.B, dtype=np.float64).reshape(n)
            C = np.zeros((p, n))
            C[i, :] = np.asarray(entry.C, dtype=np.float64).reshape(n)
            Bs.append(B)
            Cs.append(C)
            D[i, j] = float(np.asarray(entry.D).reshape(-1)[0])
    n_total = sum(A.shape[0] for A in As)
    A = block_diag(*As) if n_total else np.zeros((0, 0))
    return A, np.vstack(Bs) if n_total else np.zeros((0, m)), np.hstack(Cs) if n_total else np.zeros((p, 0)), D


def model_transfer_function(field: str, sys):
    """``(num, den, dt)`` of a SISO model, both in descending powers of s or z; ValueError if MIMO."""
    kind = _model_kind(sys)
    if kind is None:
        raise ValueError(f"{field} must be a python-control StateSpace or TransferFunction or a scipy.signal "
                         f"lti/dlti, got {type(sys).__name__}")
    if kind == "control":
        import control

        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ValueError(f"{field}: a transfer-function block is SISO (applied to each channel), but the model "
                             f"has {sys.ninputs} inputs and {sys.noutputs} outputs; give a MIMO model to "
                             "DiscreteStateSpace or StateSpace")
        tf = sys if isinstance(sys, control.TransferFunction) else control.tf(sys)
        num, den = tf.num[0][0], tf.den[0][0]
    else:
        inputs = int(sys.inputs)
        if inputs != 1:
            raise ValueError(f"{field}: a transfer-function block is SISO (applied to each channel), but the model "
                             f"has {inputs} inputs; give a MIMO model to DiscreteStateSpace or StateSpace")
        tf = sys.to_tf()
        num = np.asarray(tf.num, dtype=np.float64)
        if num.ndim > 1 and num.shape[0] != 1:
            raise ValueError(f"{field}: a transfer-function block is SISO (applied to each channel), but the model "
                             f"has {num.shape[0]} outputs; give a MIMO model to DiscreteStateSpace or StateSpace")
        num, den = num.reshape(-1), tf.den
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=np.float64)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=np.float64)), "f")
    if den.size == 0:
        raise ValueError(f"{field}: the model's denominator is zero")
    return (num if num.size else np.zeros(1)), den, _model_dt(sys, kind)


def z_to_inverse_powers(field: str, num: np.ndarray, den: np.ndarray):
    """Descending powers of z to powers of z^-1: both padded at the front to one length.

    ``num(z)/den(z)`` with ``deg den = N`` equals ``(z^-N num(z)) / (z^-N den(z))``, so
    the coefficients of ``z^-i`` are those of ``z^(N-i)``: the numerator gets
    ``N - deg num`` leading zeros. An improper model (``deg num > deg den``) is refused.
    """
    if num.size > den.size:
        raise ValueError(f"{field}: the model is improper (numerator degree {num.size - 1} above the denominator's "
                         f"{den.size - 1}), so it is not causal")
    return np.concatenate([np.zeros(den.size - num.size), num]), den.copy()


def check_model_period(block, dt) -> None:
    """ValueError unless the block's period equals the period of the model it was built from."""
    model_dt = getattr(block, "_model_dt", None)
    if model_dt is None or model_dt is True:
        return
    T = block.period(dt)
    if abs(T - model_dt) > 1e-9 * max(T, model_dt):
        raise ValueError(f"{type(block).__name__} model dt must equal the block's period {T:g} s, got "
                         f"dt={model_dt:g} s; give the block sample_time={model_dt:g} (or rate=) or resample the model")


def _discrete_model(owner: str, sys, tf: bool):
    """The matrices or polynomials of a discrete model for a discrete block; its dt."""
    if tf:
        num, den, dt = model_transfer_function(f"{owner} sys", sys)
    else:
        A, B, C, D, dt = model_state_space(f"{owner} sys", sys)
    if dt is None:
        other = "TransferFunction" if tf else "StateSpace"
        raise ValueError(f"{owner} sys is a continuous-time model; give it to {other}, or discretize it first")
    if tf:
        return (*z_to_inverse_powers(f"{owner} sys", num, den), dt)
    return A, B, C, D, dt


def _continuous_model(owner: str, sys, tf: bool):
    if tf:
        num, den, dt = model_transfer_function(f"{owner} sys", sys)
        out = (num, den)
    else:
        A, B, C, D, dt = model_state_space(f"{owner} sys", sys)
        out = (A, B, C, D)
    if dt is not None:
        other = "DiscreteTransferFunction" if tf else "DiscreteStateSpace"
        raise ValueError(f"{owner} sys is a discrete-time model (dt={dt}); give it to {other}")
    return out


def _no_extra(owner: str, **given) -> None:
    for name, value in given.items():
        if value is not None:
            raise ValueError(f"{owner}: with a model as the first argument {name} comes from the model; "
                             f"leave it out, got {name}={value!r}")


def _check_discretized(owner: str, method: str, T: float, fields: str, *coefficients: np.ndarray) -> None:
    """ValueError naming the parameters when a discretization's coefficients are not all finite."""
    if all(np.isfinite(c).all() for c in coefficients):
        return
    raise ValueError(f"{owner} {fields}: the {method} discretization at the block's period T = {T:g} s has "
                     "coefficients that are not finite (overflow: the model's time constants are far shorter "
                     "than T, or it grows too fast); use a shorter period (rate=, sample_time=) or rescale the model")


def _initial_state(owner: str, x0, n: int) -> np.ndarray:
    if x0 is None:
        return np.zeros(n)
    x = np.atleast_1d(as_float_array(f"{owner} x0", x0)).ravel()
    if x.size != n:
        raise ValueError(f"{owner} x0 must have {n} entries (the order of A), got {x.size}")
    return x


def _markov_nonzero(A, B, C) -> bool:
    """Whether any Markov parameter ``C A^k B`` (k < n) is nonzero: the system is not identically zero."""
    M = B.copy()
    for _ in range(max(1, A.shape[0])):
        if np.any(C @ M != 0.0):
            return True
        M = A @ M
    return False


def _method(owner: str, method: str, prewarp) -> tuple[str, float]:
    if method not in METHODS:
        raise ValueError(f"{owner} method must be one of {METHODS}, got {method!r}")
    if prewarp is None:
        return method, 0.0
    if method != "bilinear":
        raise ValueError(f"{owner} prewarp applies to method='bilinear' only, got method={method!r}")
    if isinstance(prewarp, bool) or not isinstance(prewarp, numbers.Real) or not np.isfinite(prewarp) or prewarp <= 0:
        raise ValueError(f"{owner} prewarp must be a positive frequency in Hz, got {prewarp!r}")
    return method, float(prewarp)


def _warped_period(owner: str, T: float, prewarp_hz: float) -> float:
    """The period whose plain bilinear transform is the prewarped one at ``T``."""
    if prewarp_hz == 0.0:
        return T
    w = 2.0 * np.pi * prewarp_hz
    if not w * T / 2.0 < np.pi / 2.0:
        raise ValueError(
            f"{owner} prewarp {prewarp_hz:g} Hz must be below the Nyquist frequency {0.5 / T:g} Hz "
            f"of the block period {T:g} s"
        )
    return 2.0 * np.tan(w * T / 2.0) / w


def discretize(A, B, C, D, T: float, method: str = "bilinear", prewarp_hz: float = 0.0):
    """Discrete ``(Ad, Bd, Cd, Dd)`` of a continuous state space at period ``T`` seconds.

    ``"zoh"``: ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] T)``, ``Cd = C``, ``Dd = D``.
    ``"bilinear"``: with ``M = I - A T'/2``, ``Ad = M^-1 (I + A T'/2)``,
    ``Bd = M^-1 B T'``, ``Cd = C M^-1``, ``Dd = D + C Bd / 2`` (scipy's generalized
    bilinear with alpha = 1/2), ``T' = T`` or, prewarped at ``f`` Hz (``w = 2 pi f``),
    ``T' = 2 tan(w T/2) / w`` so that the response at ``f`` is exact.
    """
    n, m = B.shape
    if method == "zoh":
        M = np.zeros((n + m, n + m))
        M[:n, :n] = A * T
        M[:n, n:] = B * T
        E = expm(M)
        return E[:n, :n].copy(), E[:n, n:].copy(), C.copy(), D.copy()
    Tw = _warped_period("StateSpace", T, prewarp_hz)
    eye = np.eye(n)
    M = eye - 0.5 * Tw * A
    Ad = np.linalg.solve(M, eye + 0.5 * Tw * A)
    Bd = np.linalg.solve(M, Tw * B)
    Cd = np.linalg.solve(M.T, C.T).T
    Dd = D + 0.5 * (C @ Bd)
    return Ad, Bd, Cd, Dd


# -- state-space kernels --------------------------------------------------------------
# n = x.size // 2 (the state and its scratch), m = u.size, q = y.size; the matrices are
# row-major and each starts where the previous one ends (_SS_PARAMS). Every size comes from
# an array's size, never from p: the loops write a kind's small sizes into their source as
# literals (diagrams.compiler.Variant; every size in the specialized loop), so these loops
# compile fully unrolled for the block's own n, m, q, and the sums start at their first
# term (no "0.0 +" on the loop's critical path; only the sign of a zero sum differs).

_SS_PARAMS = Fields("state-space kernel parameters", ("feedthrough", 1), ("A", ("n", "n")), ("B", ("n", "m")),
                    ("C", ("q", "n")), ("D", ("q", "m")))
_SS_STATE = Fields("state-space state", ("x", "n"), ("scratch", "n"))
_SSP = _SS_PARAMS.at
_SS_FEEDTHROUGH = int(_SSP.feedthrough)     # int globals: numba folds them in the loop (see control.py)
_SS_A = int(_SSP.A)


@njit(cache=True)
def _ss_output(k, x, u, p, y):
    n = x.size // 2
    m = u.size
    q = y.size
    c0 = _SS_A + n * n + n * m
    d0 = c0 + q * n
    feedthrough = p[_SS_FEEDTHROUGH] != 0.0
    for i in range(q):
        row = c0 + i * n
        acc = p[row] * x[0] if n > 0 else 0.0
        for j in range(1, n):
            acc += p[row + j] * x[j]
        if feedthrough:
            for j in range(m):
                acc += p[d0 + i * m + j] * u[j]
        y[i] = acc


@njit(cache=True)
def _ss_update(k, x, u, p):
    n = x.size // 2
    m = u.size
    b0 = _SS_A + n * n
    for i in range(n):
        row = _SS_A + i * n
        acc = p[row] * x[0]
        for j in range(1, n):
            acc += p[row + j] * x[j]
        for j in range(m):
            acc += p[b0 + i * m + j] * u[j]
        x[n + i] = acc
    for i in range(n):
        x[i] = x[n + i]


class _StateSpaceBlock(Block):
    """Shared machinery: ports, state, kernel parameter layout, lti of a discrete (A, B, C, D)."""

    output = staticmethod(_ss_output)
    update = staticmethod(_ss_update)

    def _declare(self, n: int, m: int, q: int, x0: np.ndarray, feedthrough: bool) -> None:
        self._has_feedthrough = bool(feedthrough)
        self.declare_input("u", m)
        self.declare_output("y", q)
        _SS_STATE.resolve(n=n).declare_states(self, x=x0, scratch=np.zeros(n))
        if not feedthrough:
            self.declare_no_feedthrough()

    def _pack(self, Ad, Bd, Cd, Dd) -> np.ndarray:
        if not self._has_feedthrough and np.any(Dd != 0.0):
            raise ValueError(
                f"{type(self).__name__} D became nonzero, but the block was built without direct feedthrough "
                "(its D was zero); make a new block"
            )
        (n, m), q = Bd.shape, Cd.shape[0]
        return _SS_PARAMS.resolve(n=n, m=m, q=q).pack(feedthrough=1.0 if self._has_feedthrough else 0.0,
                                                      A=Ad, B=Bd, C=Cd, D=Dd)

    def discrete(self, dt: float | None = None):
        """The discrete ``(A, B, C, D)`` the kernel runs; ``dt`` is the diagram's base period."""
        raise NotImplementedError


class DiscreteStateSpace(_StateSpaceBlock):
    """``y[k] = C x[k] + D u[k]``, ``x[k+1] = A x[k] + B u[k]``, ``x[0] = x0`` (default 0).

    Equals ``scipy.signal.dlsim((A, B, C, D, T), u, x0=x0)``. ``A`` n x n, ``B`` n x m,
    ``C`` q x n, ``D`` q x m (``D=0`` for zeros). Ports: input ``u`` (width m),
    output ``y`` (width q); direct feedthrough only if ``D`` has a nonzero entry.
    Parameters ``A``, ``B``, ``C``, ``D`` (changeable by ``set_param``, same shapes;
    ``D`` cannot become nonzero on a block built without feedthrough). States
    ``x`` (n) and ``scratch`` (n, work space of the update). The matrices act on
    the block's own samples (at ``rate=r`` one step is r base ticks).
    ``lti()`` is exactly ``(A, B, C, D, T)``.
    """

    def __init__(self, A, B=None, C=None, D=None, x0=None, **kw):
        super().__init__(**kw)
        self._model_dt = None
        if is_model(A):
            _no_extra("DiscreteStateSpace", B=B, C=C, D=D)
            A, B, C, D, self._model_dt = _discrete_model("DiscreteStateSpace", A, tf=False)
        elif B is None or C is None:
            raise ValueError("DiscreteStateSpace needs A, B and C (or a python-control or scipy model as the first "
                             f"argument), got B={B!r}, C={C!r}")
        A, B, C, D = check_state_space("DiscreteStateSpace", A, B, C, D)
        n, m, q = A.shape[0], B.shape[1], C.shape[0]
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D)):
            self.declare_param(name, value)
        self._declare(n, m, q, _initial_state("DiscreteStateSpace", x0, n), bool(np.any(D != 0.0)))

    def configure(self, dt):
        check_model_period(self, dt)

    def pack_params(self, values, dt):
        A, B, C, D = check_state_space("DiscreteStateSpace", values["A"], values["B"], values["C"], values["D"])
        return self._pack(A, B, C, D)

    def discrete(self, dt: float | None = None):
        return tuple(self.params[n].copy() for n in "ABCD")

    def lti(self, dt: float | None = None):
        return StateSpaceLTI(*self.discrete(), lti_period(self, dt))


class StateSpace(_StateSpaceBlock):
    """A continuous ``x' = A x + B u``, ``y = C x + D u`` discretized at the block's period.

    ``method="bilinear"`` (Tustin; ``prewarp`` a frequency in Hz where the
    discrete frequency response is made exact) or ``"zoh"`` (zero-order hold on
    the input: exact at the sample instants for piecewise-constant inputs). The
    discrete system is :func:`discretize` at ``T`` = the block period, the same
    as ``scipy.signal.cont2discrete((A, B, C, D), T, method)`` and
    ``control.sample_system(ss, T, "tustin"|"zoh", prewarp_frequency=2 pi prewarp)``;
    it is recomputed when the diagram is compiled or a parameter is set.

    Ports: input ``u`` (width m), output ``y`` (width q). Direct feedthrough: with
    ``"zoh"`` only if ``D`` is nonzero; with ``"bilinear"`` unless the system is
    identically zero (``D = 0`` and every ``C A^k B = 0``). Parameters ``A``,
    ``B``, ``C``, ``D`` (continuous, SI units of the model) and ``prewarp`` [Hz,
    0 = none]. States ``x`` (the discrete state, ``x0`` at tick 0; with ``"zoh"``
    it is the continuous state at the sample instants) and ``scratch``.
    """

    def __init__(self, A, B=None, C=None, D=None, method: str = "bilinear", prewarp: float | None = None, x0=None,
                 **kw):
        super().__init__(**kw)
        if is_model(A):
            _no_extra("StateSpace", B=B, C=C, D=D)
            A, B, C, D = _continuous_model("StateSpace", A, tf=False)
        elif B is None or C is None:
            raise ValueError("StateSpace needs A, B and C (or a python-control or scipy model as the first "
                             f"argument), got B={B!r}, C={C!r}")
        A, B, C, D = check_state_space("StateSpace", A, B, C, D)
        self.method, prewarp_hz = _method("StateSpace", method, prewarp)
        n, m, q = A.shape[0], B.shape[1], C.shape[0]
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D)):
            self.declare_param(name, value)
        self.declare_param("prewarp", prewarp_hz)
        if self.method == "zoh":
            feedthrough = bool(np.any(D != 0.0))
        else:
            feedthrough = bool(np.any(D != 0.0)) or _markov_nonzero(A, B, C)
        self._declare(n, m, q, _initial_state("StateSpace", x0, n), feedthrough)

    def _discretize(self, values, T):
        A, B, C, D = check_state_space("StateSpace", values["A"], values["B"], values["C"], values["D"])
        prewarp = float(values["prewarp"])
        if prewarp < 0 or (prewarp > 0 and self.method != "bilinear"):
            raise ValueError(f"StateSpace prewarp must be 0 (none) or a positive frequency in Hz for bilinear, got {prewarp!r}")
        if not self._has_feedthrough and (np.any(D != 0.0) or (self.method == "bilinear" and _markov_nonzero(A, B, C))):
            raise ValueError(
                "StateSpace: the new matrices give direct feedthrough (nonzero discrete D), but the block was "
                "built without it; make a new block"
            )
        with np.errstate(over="ignore", invalid="ignore"):
            Ad, Bd, Cd, Dd = discretize(A, B, C, D, T, self.method, prewarp)
        _check_discretized("StateSpace", self.method, T, "A, B, C, D", Ad, Bd, Cd, Dd)
        if not self._has_feedthrough:
            Dd = np.zeros_like(Dd)     # D = 0 and every C A^k B = 0: the exact Dd is 0, drop rounding residue
        return Ad, Bd, Cd, Dd

    def pack_params(self, values, dt):
        return self._pack(*self._discretize(values, self.period(dt)))

    def discrete(self, dt: float | None = None):
        return self._discretize(self.params, require_period(self, dt))

    def lti(self, dt: float | None = None):
        T = require_period(self, dt)
        return StateSpaceLTI(*self._discretize(self.params, T), T)


# -- transfer functions: direct form II transposed ----------------------------------------
# The filter of order L is normalized so a0 = 1: b0, then b1 .. bL, then a1 .. aL (_TF_PARAMS); the
# state is z of each channel, channel-major: channel c's delays at c * L .. c * L + L - 1. The kernels
# take L from the state's size (L = x.size // w), as the state-space kernels take n: a literal in the
# loops, so the recursion compiles unrolled for the block's own order and width.

_TF_PARAMS = Fields("DF2T kernel parameters", ("feedthrough", 1), ("b0", 1), ("b", "L"), ("a", "L"))
_TF_BASE, _TF_PER_L = _TF_PARAMS.linear("L")
_TF_FEEDTHROUGH = int(_TF_BASE.feedthrough)     # int globals, folded by numba (see the state-space kernels)
_TF_B0 = int(_TF_BASE.b0)
_TF_B = int(_TF_BASE.b)
_TF_A = int(_TF_BASE.a)
_TF_A_PER_L = int(_TF_PER_L.a)


@njit(cache=True)
def _df2t_output(k, x, u, p, y):
    w = y.size
    L = x.size // w if w > 0 else 0
    if L == 0:
        for c in range(w):
            y[c] = p[_TF_B0] * u[c] if p[_TF_FEEDTHROUGH] != 0.0 else 0.0
    elif p[_TF_FEEDTHROUGH] != 0.0:
        b0 = p[_TF_B0]
        for c in range(w):
            y[c] = b0 * u[c] + x[c * L]
    else:
        for c in range(w):
            y[c] = x[c * L]


@njit(cache=True)
def _df2t_update(k, x, u, p):
    w = u.size
    L = x.size // w if w > 0 else 0
    if L == 0:
        return
    a = _TF_A + _TF_A_PER_L * L
    b0 = p[_TF_B0]
    for c in range(w):
        xc = u[c]
        base = c * L
        yc = b0 * xc + x[base]
        for i in range(L - 1):
            x[base + i] = x[base + i + 1] + xc * p[_TF_B + i] - yc * p[a + i]
        x[base + L - 1] = xc * p[_TF_B + L - 1] - yc * p[a + L - 1]


def _df2t_lti(b: np.ndarray, a: np.ndarray, w: int, T):
    """Per-channel realization of the DF2T recursion (observer form), block-diagonal over w channels."""
    L = b.size - 1
    A1 = np.zeros((L, L))
    A1[:, 0] = -a[1:]
    A1[np.arange(L - 1), np.arange(1, L)] = 1.0
    B1 = (b[1:] - a[1:] * b[0]).reshape(L, 1)
    C1 = np.zeros((1, L))
    if L:
        C1[0, 0] = 1.0
    eye = np.eye(w)
    return StateSpaceLTI(np.kron(eye, A1), np.kron(eye, B1), np.kron(eye, C1), b[0] * eye, T)


class _TransferFunctionBlock(Block):
    """Shared machinery of the DF2T filters: ports, state, parameter layout, lti."""

    output = staticmethod(_df2t_output)
    update = staticmethod(_df2t_update)

    def _declare(self, order: int, feedthrough: bool, width: int | None) -> None:
        self.order = order
        self._has_feedthrough = bool(feedthrough)
        self.declare_input("u", width)
        self.declare_output("y", width)
        if not feedthrough:
            self.declare_no_feedthrough()

    def configure(self, dt):
        check_model_period(self, dt)
        self.declare_state("z", np.zeros(self.order * self.output_width("y")))

    def _pack(self, b: np.ndarray, a: np.ndarray) -> np.ndarray:
        if not self._has_feedthrough and b[0] != 0.0:
            raise ValueError(
                f"{type(self).__name__}: the new coefficients give direct feedthrough (b0 != 0), but the block "
                "was built without it; make a new block"
            )
        L = b.size - 1
        return _TF_PARAMS.resolve(L=L).pack(feedthrough=1.0 if self._has_feedthrough else 0.0, b0=b[:1], b=b[1:],
                                            a=a[1:])

    def coefficients(self, dt: float | None = None):
        """The normalized ``(b, a)`` in powers of ``z^-1`` (``a[0] = 1``, equal lengths) the kernel runs."""
        raise NotImplementedError

    def lti(self, dt: float | None = None):
        w = self.outputs["y"].width
        if w is None:
            raise ValueError(f"{type(self).__name__}.lti(): the width is inherited and not known yet; compile first or give width=")
        b, a = self.coefficients(dt)
        return _df2t_lti(b, a, w, self._lti_dt(dt))

    def _lti_dt(self, dt):
        return lti_period(self, dt)


def _polynomial(owner: str, field: str, value) -> np.ndarray:
    arr = np.atleast_1d(as_float_array(f"{owner} {field}", value))
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{owner} {field} must be a non-empty 1-D sequence of coefficients, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{owner} {field} must be finite")
    return arr


def _check_lfilter(num, den):
    b = _polynomial("DiscreteTransferFunction", "num", num)
    a = _polynomial("DiscreteTransferFunction", "den", den)
    if a[0] == 0.0:
        raise ValueError(f"DiscreteTransferFunction den[0] must be nonzero (it normalizes the filter), got den={a.tolist()}")
    L = max(a.size, b.size)
    bb, aa = np.zeros(L), np.zeros(L)
    bb[: b.size] = b / a[0]
    aa[: a.size] = a / a[0]
    return bb, aa


class DiscreteTransferFunction(_TransferFunctionBlock):
    """A digital filter in powers of ``z^-1``, applied to each channel: ``scipy.signal.lfilter``.

    ``H(z) = (num[0] + num[1] z^-1 + ... ) / (den[0] + den[1] z^-1 + ...)``, i.e.
    ``den[0] y[k] = num[0] u[k] + num[1] u[k-1] + ... - den[1] y[k-1] - ...`` with
    zero initial conditions: ``y`` equals ``lfilter(num, den, u, axis=0)`` for a
    signal of any width (every channel filtered independently by the same
    filter). Note the convention is lfilter's (coefficients of ``z^-1``, shorter
    one padded at the end), not python-control's (descending powers of ``z``):
    ``num=[0, 1], den=[1, -a]`` is ``z^-1 / (1 - a z^-1) = 1 / (z - a)``.

    Ports: input ``u``, output ``y``, any width (inherited unless ``width``
    fixes it); direct feedthrough only if ``num[0] != 0``. Parameters ``num``,
    ``den`` (changeable by ``set_param`` with the same lengths). State ``z``: the
    DF2T delays of each channel (``max(len(num), len(den)) - 1`` per channel).
    """

    def __init__(self, num, den=None, width: int | None = None, **kw):
        super().__init__(**kw)
        self._model_dt = None
        if is_model(num):
            _no_extra("DiscreteTransferFunction", den=den)
            num, den, self._model_dt = _discrete_model("DiscreteTransferFunction", num, tf=True)
        elif den is None:
            raise ValueError("DiscreteTransferFunction needs num and den (or a python-control or scipy model as the "
                             "first argument), got den=None")
        b, a = _check_lfilter(num, den)
        self.declare_param("num", _polynomial("DiscreteTransferFunction", "num", num))
        self.declare_param("den", _polynomial("DiscreteTransferFunction", "den", den))
        self._declare(b.size - 1, b[0] != 0.0, width)

    def pack_params(self, values, dt):
        return self._pack(*_check_lfilter(values["num"], values["den"]))

    def coefficients(self, dt: float | None = None):
        return _check_lfilter(self.params["num"], self.params["den"])


def _check_continuous_tf(num, den):
    b = _polynomial("TransferFunction", "num", num)
    a = _polynomial("TransferFunction", "den", den)
    if a[0] == 0.0:
        raise ValueError(f"TransferFunction den[0] (the leading coefficient) must be nonzero, got den={a.tolist()}")
    nz = np.flatnonzero(b)
    b = b[nz[0]:] if nz.size else np.zeros(1)
    if b.size > a.size:
        raise ValueError(
            f"TransferFunction num has degree {b.size - 1} above the degree {a.size - 1} of den: "
            "the transfer function is improper (not causal)"
        )
    bb = np.zeros(a.size)
    bb[a.size - b.size:] = b
    return bb / a[0], a / a[0]


def _companion(b: np.ndarray, a: np.ndarray):
    """Controllable canonical realization of ``b(s)/a(s)`` (equal lengths, a[0] = 1)."""
    n = a.size - 1
    A = np.zeros((n, n))
    if n:
        A[0, :] = -a[1:]
        A[np.arange(1, n), np.arange(n - 1)] = 1.0
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    C = (b[1:] - b[0] * a[1:]).reshape(1, n)
    D = np.array([[b[0]]])
    return A, B, C, D


def _poly_power(p: np.ndarray, k: int) -> np.ndarray:
    out = np.ones(1)
    for _ in range(k):
        out = np.convolve(out, p)
    return out


def _bilinear_tf(b: np.ndarray, a: np.ndarray, c: float):
    """Substitute ``s = c (z - 1)/(z + 1)`` in ``b(s)/a(s)``; coefficients in descending powers of z."""
    n = a.size - 1
    zm, zp = np.array([1.0, -1.0]), np.array([1.0, 1.0])

    def sub(poly):
        out = np.zeros(n + 1)
        for i, coef in enumerate(poly):      # coef of s^(n - i)
            j = n - i
            out += coef * c ** j * np.convolve(_poly_power(zm, j), _poly_power(zp, n - j))
        return out

    nb, na = sub(b), sub(a)
    return nb / na[0], na / na[0]


def _zoh_tf(b: np.ndarray, a: np.ndarray, T: float):
    A, B, C, D = _companion(b, a)
    Ad, Bd, Cd, Dd = discretize(A, B, C, D, T, "zoh")
    if not (np.isfinite(Ad).all() and np.isfinite(Bd).all()):
        return np.full(a.size, np.inf), np.full(a.size, np.inf)     # refused by the caller, naming num, den
    den = np.poly(Ad) if A.size else np.ones(1)
    num = (np.poly(Ad - Bd @ Cd) if A.size else np.ones(1)) + (Dd[0, 0] - 1.0) * den
    num = np.real(num)
    den = np.real(den)
    if b[0] == 0.0:
        num[0] = 0.0
    return num, den


class TransferFunction(_TransferFunctionBlock):
    """A continuous ``num(s)/den(s)`` (descending powers of s) discretized at the block's period.

    Applied to each channel of a signal of any width. ``method="bilinear"``
    substitutes ``s = (2/T)(z - 1)/(z + 1)`` (with ``prewarp`` f Hz, ``w = 2 pi f``:
    ``s = (w / tan(w T / 2)) (z - 1)/(z + 1)``, exact at f); ``"zoh"`` is the
    zero-order-hold equivalent (exact step response at the sample instants).
    The discrete filter is the one of ``scipy.signal.cont2discrete((num, den), T,
    method)`` and ``control.sample_system(tf, T, "tustin"|"zoh",
    prewarp_frequency=2 pi prewarp)``, run as a DF2T recursion; it is recomputed
    when the diagram is compiled or a parameter is set.

    ``den[0]`` must be nonzero and the function proper (``deg num <= deg den``;
    leading zeros of num are ignored). Ports: input ``u``, output ``y``, any width
    (inherited unless ``width``). Direct feedthrough: with ``"zoh"`` only if
    ``deg num == deg den``; with ``"bilinear"`` unless ``num`` is zero.
    Parameters ``num``, ``den``, ``prewarp`` [Hz, 0 = none]. State ``z``.
    """

    def __init__(self, num, den=None, method: str = "bilinear", prewarp: float | None = None,
                 width: int | None = None, **kw):
        super().__init__(**kw)
        if is_model(num):
            _no_extra("TransferFunction", den=den)
            num, den = _continuous_model("TransferFunction", num, tf=True)
        elif den is None:
            raise ValueError("TransferFunction needs num and den (or a python-control or scipy model as the first "
                             "argument), got den=None")
        b, a = _check_continuous_tf(num, den)
        self.method, prewarp_hz = _method("TransferFunction", method, prewarp)
        self.declare_param("num", _polynomial("TransferFunction", "num", num))
        self.declare_param("den", _polynomial("TransferFunction", "den", den))
        self.declare_param("prewarp", prewarp_hz)
        feedthrough = b[0] != 0.0 if self.method == "zoh" else bool(np.any(b != 0.0))
        self._declare(a.size - 1, feedthrough, width)

    def _coefficients(self, values, T):
        b, a = _check_continuous_tf(values["num"], values["den"])
        prewarp = float(values["prewarp"])
        if prewarp < 0 or (prewarp > 0 and self.method != "bilinear"):
            raise ValueError(f"TransferFunction prewarp must be 0 (none) or a positive frequency in Hz for bilinear, got {prewarp!r}")
        with np.errstate(over="ignore", invalid="ignore"):
            if self.method == "zoh":
                num, den = _zoh_tf(b, a, T)
            else:
                num, den = _bilinear_tf(b, a, 2.0 / _warped_period("TransferFunction", T, prewarp))
        _check_discretized("TransferFunction", self.method, T, "num, den", num, den)
        return num, den

    def pack_params(self, values, dt):
        return self._pack(*self._coefficients(values, self.period(dt)))

    def coefficients(self, dt: float | None = None):
        return self._coefficients(self.params, require_period(self, dt))

    def _lti_dt(self, dt):
        return require_period(self, dt)
