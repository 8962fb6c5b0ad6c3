"""Continuous nonlinear systems: a block for user ODEs, integrated by fixed-step sub-steps.

:class:`ODE` holds a continuous system given by two functions of the user::

    dx/dt = f(t, x, u, p)        derivative(t, x, u, p, dx)   writes dx (n entries)
    y     = g(t, x, u, p)        output(t, x, u, p, y)        writes y (q entries)

with ``t`` in seconds, ``x`` the state (n), ``u`` the input (m), ``p`` the
user's parameters (flattened, in declaration order) and the units of the
user's model. Over each block period ``T`` (:meth:`Block.period`: the diagram's
base period times the block's rate) the block integrates ``x`` with
``substeps`` fixed steps ``h = T / substeps`` of the chosen method, the input
held at its value of the tick (zero-order hold), as the loop's tick requires:

    y[k]   = g(t_k, x[k], u[k], p)                   output at tick k, t_k = k dt
    x[k+1] = Phi_T(t_k, x[k]; u[k])                   the integrated flow over [t_k, t_k + T]

so the output at tick k reads the state at t_k, and the update advances it by
one period. Methods, one step from ``(t, x)`` with ``u`` held:

``"rk4"`` (default; classical Runge-Kutta, global error O(h^4))::

    k1 = f(t, x)            k2 = f(t + h/2, x + h/2 k1)
    k3 = f(t + h/2, x + h/2 k2)   k4 = f(t + h, x + h k3)
    x <- x + h/6 (k1 + 2 k2 + 2 k3 + k4)

``"heun"`` (explicit trapezoid, O(h^2))::

    k1 = f(t, x)            k2 = f(t + h, x + h k1)          x <- x + h/2 (k1 + k2)

``"semi-implicit-euler"`` (symplectic Euler, O(h); for stiff mechanical contact).
It needs ``positions=n_q``: the first ``n_q`` state components are the
positions ``q = x[:n_q]``, all the others (``x[n_q:]``: velocities, and any
other state such as a motor current) are updated first, and the positions
then move with the *new* values::

    x[n_q:] <- x[n_q:] + h f(t, q, v)[n_q:]           velocities from the forces at the old positions
    q       <- q + h f(t, q, v_new)[:n_q]             positions from the new velocities

(two derivative evaluations per step; for ``dq/dt = v`` this is
``q <- q + h v_new``). On an undamped oscillator of angular frequency w it is
stable for ``h w < 2`` and keeps the energy bounded (explicit Euler's grows
without bound at every step size), the scheme of the robot and tissue plants.

Ports: input ``u`` (width ``inputs``; none when ``inputs=0``), output ``y``
(width ``outputs``; the whole state when no output function is given). Direct
feedthrough from ``u`` to ``y`` only with ``feedthrough=True`` (the output
function reads ``u``); without it the block closes loops without a delay.

Parameters (changeable by ``set_param`` without recompiling): the user's, by
name, and ``substeps`` (a positive integer). States: ``x`` (n, the continuous
state at the tick) and ``scratch`` (work space of the update: 4 n entries for
``rk4`` and ``heun``, 2 n for ``semi-implicit-euler``).

Checks. At construction the user's functions are run once at ``t = 0``,
``x = x0``, ``u = 0``: a function that writes past its output array (``dx`` or
``y``), leaves an entry unwritten, writes into ``x``, returns the wrong number
of values (:meth:`ODE.from_function`), or reads ``u`` in the output without
``feedthrough=True`` raises ValueError naming the block and the field. While
running, a state that is no longer finite (a NaN or inf derivative) raises
:class:`ODEError` naming the block, the state entry and the time, wrapped by
the simulator in a ``SimulationError``; the state is left as it was before the
failed update.

Linearization. ``lti()`` is None, so
:func:`palpate.diagrams.analysis.linearize` takes the central finite
differences of the compiled tick: the discrete model of the *integrated*
block (its ``Phi_T``), with the scratch entries pruned. The continuous
Jacobians ``A = df/dx``, ``B = df/du`` (and ``C = dg/dx``, ``D = dg/du``) at an
operating point come from :meth:`ODE.jacobians`.
"""

from __future__ import annotations

import inspect
import itertools
import numbers

import numba
import numpy as np
from numba import njit

from . import checks
from .base import Block, as_float_array
from .layout import Fields

__all__ = ["ODE", "ODEError", "METHODS"]

METHODS = ("rk4", "heun", "semi-implicit-euler")

_RESERVED = ("substeps",)
_GUARD = 4
_SENTINELS = (3.0e300, -2.5e300)

_MAX_SUBSTEPS = 1_000_000

_serials = itertools.count(1)
_labels: dict[int, str] = {}
_jitted: dict[int, tuple] = {}
_kernel_cache: dict[tuple, tuple] = {}
_wrapper_cache: dict[tuple, tuple] = {}

# Codes of ODEError (what the kernel found).
NON_FINITE, RHS_WIDTH, OUTPUT_WIDTH = 1, 2, 3


class ODEError(ValueError):
    """A failure inside an ODE block's kernel while running.

    ``code``: 1 a state entry became NaN or inf, 2 ``rhs`` returned the wrong
    number of values, 3 the output function did; ``who`` identifies the block
    (its serial number) or the function (its name); ``t`` [s] is the start of
    the failed update; ``index`` the state entry (or the number of values
    returned); ``value`` the offending value (or the number expected).
    """

    def __init__(self, code, who, t, index, value):
        super().__init__(code, who, t, index, value)
        self.code, self.who, self.t, self.index, self.value = int(code), who, float(t), int(index), value

    def __str__(self) -> str:
        label = self.who if isinstance(self.who, str) else _labels.get(int(self.who), f"#{self.who}")
        if self.code == NON_FINITE:
            return (f"ODE {label!r}: state x[{self.index}] became {self.value} while integrating from t = {self.t:g} s; "
                    "the derivative returned NaN or inf there (or the step is too large for the system); "
                    "the state is left at its value before this update")
        what = "rhs" if self.code == RHS_WIDTH else "output"
        return f"ODE {label!r}: {what} returned {self.index} values, expected {int(self.value)} (at t = {self.t:g} s)"


def jit_user_function(owner: str, field: str, fn):
    """``fn`` as a numba dispatcher (compiled once per function object)."""
    if fn is None:
        return None
    if not callable(fn):
        raise ValueError(f"{owner} {field} must be a function, got {fn!r}")
    if isinstance(fn, numba.core.dispatcher.Dispatcher) or numba.config.DISABLE_JIT:
        return fn
    memo = _jitted.get(id(fn))
    if memo is not None and memo[0] is fn:
        return memo[1]
    jitted = njit(fn)
    _jitted[id(fn)] = (fn, jitted)
    return jitted


def _arity(fn) -> int | None:
    try:
        params = inspect.signature(getattr(fn, "py_func", fn)).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params):
        return None
    return sum(1 for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD))


# -- kernels --------------------------------------------------------------------------------
# The update integrates xs and commits it to x only when it is finite.

_ODE_PARAMS = Fields("ODE kernel parameters", ("user", "npu"), ("dt", 1), ("h", 1), ("substeps", 1), ("serial", 1))
"""The user's parameters (npu values), the base period dt, the sub-step h, the sub-step count, the block's serial."""
_ODE_SCRATCH = Fields("ODE scratch", ("xs", "n"), ("xt", "n"), ("kk", "n"), ("acc", "n"))
"""The work space of rk4 and heun: the integrated state, a trial state, a slope, the accumulated step."""
_ODE_SCRATCH_SEMI = Fields("ODE scratch (semi-implicit Euler)", ("xs", "n"), ("kk", "n"))
_ODE_STATE = Fields("ODE state", ("x", "n"), ("scratch", _ODE_SCRATCH))
_ODE_STATE_SEMI = Fields("ODE state (semi-implicit Euler)", ("x", "n"), ("scratch", _ODE_SCRATCH_SEMI))


def _state_layout(method: str) -> Fields:
    return _ODE_STATE_SEMI if method == "semi-implicit-euler" else _ODE_STATE


def _make_kernels(derivative, output, n: int, npu: int, nq: int, method: str):
    f = derivative
    g = output
    P = _ODE_PARAMS.resolve(npu=npu).at
    X = _state_layout(method).resolve(n=n).at

    if g is None:
        def ode_output(k, x, u, p, y):
            for i in range(n):
                y[i] = x[X.x + i]
    else:
        def ode_output(k, x, u, p, y):
            g(k * p[P.dt], x[X.x:X.x + n], u, p[P.user:P.user + npu], y)

    def commit(x, xs, t0, p):
        for i in range(n):
            if not (xs[i] - xs[i] == 0.0):
                raise ODEError(NON_FINITE, int(p[P.serial]), t0, i, xs[i])
        for i in range(n):
            x[X.x + i] = xs[i]

    if method == "rk4":
        def ode_update(k, x, u, p):
            pu = p[P.user:P.user + npu]
            h = p[P.h]
            t0 = k * p[P.dt]
            xs, xt = x[X.scratch.xs:X.scratch.xs + n], x[X.scratch.xt:X.scratch.xt + n]
            kk, acc = x[X.scratch.kk:X.scratch.kk + n], x[X.scratch.acc:X.scratch.acc + n]
            for i in range(n):
                xs[i] = x[X.x + i]
            for s in range(int(p[P.substeps])):
                t = t0 + s * h
                f(t, xs, u, pu, kk)
                for i in range(n):
                    acc[i] = xs[i] + (h / 6.0) * kk[i]
                    xt[i] = xs[i] + (0.5 * h) * kk[i]
                f(t + 0.5 * h, xt, u, pu, kk)
                for i in range(n):
                    acc[i] += (h / 3.0) * kk[i]
                    xt[i] = xs[i] + (0.5 * h) * kk[i]
                f(t + 0.5 * h, xt, u, pu, kk)
                for i in range(n):
                    acc[i] += (h / 3.0) * kk[i]
                    xt[i] = xs[i] + h * kk[i]
                f(t + h, xt, u, pu, kk)
                for i in range(n):
                    xs[i] = acc[i] + (h / 6.0) * kk[i]
            commit(x, xs, t0, p)
    elif method == "heun":
        def ode_update(k, x, u, p):
            pu = p[P.user:P.user + npu]
            h = p[P.h]
            t0 = k * p[P.dt]
            xs, xt = x[X.scratch.xs:X.scratch.xs + n], x[X.scratch.xt:X.scratch.xt + n]
            kk, acc = x[X.scratch.kk:X.scratch.kk + n], x[X.scratch.acc:X.scratch.acc + n]
            for i in range(n):
                xs[i] = x[X.x + i]
            for s in range(int(p[P.substeps])):
                t = t0 + s * h
                f(t, xs, u, pu, kk)
                for i in range(n):
                    acc[i] = xs[i] + (0.5 * h) * kk[i]
                    xt[i] = xs[i] + h * kk[i]
                f(t + h, xt, u, pu, kk)
                for i in range(n):
                    xs[i] = acc[i] + (0.5 * h) * kk[i]
            commit(x, xs, t0, p)
    else:
        def ode_update(k, x, u, p):
            pu = p[P.user:P.user + npu]
            h = p[P.h]
            t0 = k * p[P.dt]
            xs, kk = x[X.scratch.xs:X.scratch.xs + n], x[X.scratch.kk:X.scratch.kk + n]
            for i in range(n):
                xs[i] = x[X.x + i]
            for s in range(int(p[P.substeps])):
                t = t0 + s * h
                f(t, xs, u, pu, kk)
                for i in range(nq, n):
                    xs[i] += h * kk[i]
                f(t, xs, u, pu, kk)
                for i in range(nq):
                    xs[i] += h * kk[i]
            commit(x, xs, t0, p)

    if numba.config.DISABLE_JIT:
        return ode_output, ode_update
    commit = njit(commit)
    return njit(ode_output), njit(ode_update)


def _kernels(derivative, output, n: int, npu: int, nq: int, method: str):
    """The (output, update) kernels for these user functions and sizes, made once and shared."""
    key = (id(derivative), id(output), n, npu, nq, method)
    memo = _kernel_cache.get(key)
    if memo is not None and memo[0] is derivative and memo[1] is output:
        return memo[2]
    kernels = _make_kernels(derivative, output, n, npu, nq, method)
    _kernel_cache[key] = (derivative, output, kernels)
    return kernels


def _wrap_rhs(rhs, n: int, with_p: bool, label: str):
    """An in-place ``derivative(t, x, u, p, dx)`` around ``rhs(t, x, u[, p]) -> dx``."""
    def derivative(t, x, u, p, dx):
        r = rhs(t, x, u, p) if with_p else rhs(t, x, u)
        if len(r) != n:
            raise ODEError(RHS_WIDTH, label, t, len(r), n)
        for i in range(n):
            dx[i] = r[i]
    if numba.config.DISABLE_JIT:
        return derivative
    return njit(derivative)


def _wrap_output(out, q: int, with_p: bool, label: str):
    """An in-place ``output(t, x, u, p, y)`` around ``output(t, x, u[, p]) -> y``."""
    def output(t, x, u, p, y):
        r = out(t, x, u, p) if with_p else out(t, x, u)
        if len(r) != q:
            raise ODEError(OUTPUT_WIDTH, label, t, len(r), q)
        for i in range(q):
            y[i] = r[i]
    if numba.config.DISABLE_JIT:
        return output
    return njit(output)


# -- the block ------------------------------------------------------------------------------


class ODE(Block):
    """A continuous system ``dx/dt = f(t, x, u, p)``, ``y = g(t, x, u, p)`` integrated over each period.

    See the module docstring for the equations, the methods and the checks.

    Arguments:
        derivative: numba function (a plain Python one is compiled with ``numba.njit``)
            ``derivative(t, x, u, p, dx)`` writing ``dx/dt`` into ``dx`` (n entries).
        x0: initial state, a 1-D vector of n finite numbers (units of the model).
        inputs: width m of the input port ``u`` (0: no input).
        output: optional ``output(t, x, u, p, y)`` writing the q outputs; None: ``y = x``.
        outputs: q, required with ``output`` (default n).
        feedthrough: True if ``output`` reads ``u`` (direct feedthrough u -> y).
        params: the user's parameters, a dict ``{name: value}`` (scalars or arrays; the
            functions see them flattened and concatenated in this order as ``p``) or one
            array (named ``"p"``). Changeable by ``set_param("block.name", value)``.
        substeps: sub-steps per block period, a positive integer (also a parameter).
        method: ``"rk4"``, ``"heun"`` or ``"semi-implicit-euler"``.
        positions: for ``"semi-implicit-euler"``: the number n_q of leading state
            components that are positions (1 <= n_q < n); the rest are velocities.
        label: the name used in error messages (default: the derivative's name).
        rate, offset, sample_time: as every block (:class:`Block`).
    """

    def __init__(self, derivative, x0, *, inputs: int = 0, output=None, outputs: int | None = None,
                 feedthrough: bool = False, params=None, substeps: int = 1, method: str = "rk4",
                 positions: int | None = None, label: str | None = None, **kw):
        super().__init__(**kw)
        name = label or getattr(getattr(derivative, "py_func", derivative), "__name__", "ode")
        owner = f"ODE {name!r}"
        self.label = str(name)
        self.serial = next(_serials)
        _labels[self.serial] = self.label

        if not isinstance(method, str) or method not in METHODS:
            raise ValueError(f"{owner} method must be one of {METHODS}, got {method!r}")
        self.method = method
        substeps = checks.count(f"{owner} substeps", substeps)
        if substeps > _MAX_SUBSTEPS:
            raise ValueError(f"{owner} substeps must be at most {_MAX_SUBSTEPS:,}, got {substeps}")
        m = checks.count(f"{owner} inputs", inputs, 0)

        x0 = as_float_array(f"{owner} x0", x0)
        if x0.ndim == 0:
            x0 = x0.reshape(1)
        if x0.ndim != 1 or x0.size == 0:
            raise ValueError(f"{owner} x0 must be a non-empty 1-D vector, got shape {x0.shape}")
        if not np.isfinite(x0).all():
            raise ValueError(f"{owner} x0 must be finite, got {x0.tolist()}")
        n = x0.size

        if method == "semi-implicit-euler":
            if positions is None:
                raise ValueError(
                    f"{owner} method 'semi-implicit-euler' needs positions=n_q: how many leading state "
                    f"components are positions (the rest are velocities); the state has {n}")
            nq = checks.count(f"{owner} positions", positions)
            if not nq < n:
                raise ValueError(f"{owner} positions must be between 1 and {n - 1} (the state has {n}), got {nq}")
        elif positions is not None:
            raise ValueError(f"{owner} positions applies to method='semi-implicit-euler' only, got method={method!r}")
        else:
            nq = 0

        if output is None:
            if outputs is not None and outputs != n:
                raise ValueError(f"{owner} outputs: without an output function y is the state ({n}), got {outputs!r}")
            q = n
        else:
            if outputs is None:
                raise ValueError(f"{owner} outputs: give the width q of y written by the output function")
            q = checks.count(f"{owner} outputs", outputs)

        values = self._user_params(owner, params)
        for pname, value in values.items():
            self.declare_param(pname, value)
        self.declare_param("substeps", float(substeps))
        self._user_names = list(values)
        npu = int(sum(v.size for v in values.values()))

        self._derivative = jit_user_function(owner, "derivative", derivative)
        self._output_fn = jit_user_function(owner, "output", output)
        self.n, self.m, self.q, self.n_positions = n, m, q, nq
        self.feedthrough_declared = bool(feedthrough)
        self._probe(owner, x0, self._flat_user(values))

        if m:
            self.declare_input("u", m)
        self.declare_output("y", q)
        layout = _state_layout(method)
        scratch = np.zeros(layout.resolve(n=n).size_of("scratch"))
        layout.declare_states(self, dims={"n": n}, x=x0, scratch=scratch)
        if m and feedthrough:
            self.declare_direct_feedthrough(("u", "y"))
        else:
            self.declare_no_feedthrough()
        self._kernel_pair = _kernels(self._derivative, self._output_fn, n, npu, nq, method)

    # -- construction helpers -----------------------------------------------------------------

    @staticmethod
    def _user_params(owner: str, params) -> dict[str, np.ndarray]:
        if params is None:
            return {}
        if isinstance(params, dict):
            out = {}
            for pname, value in params.items():
                if pname in _RESERVED:
                    raise ValueError(f"{owner} params: {pname!r} is the block's own parameter; rename it")
                out[pname] = as_float_array(f"{owner} parameter {pname!r}", value)
            return out
        return {"p": np.atleast_1d(as_float_array(f"{owner} params", params)).ravel()}

    def _flat_user(self, values) -> np.ndarray:
        parts = [np.ravel(values[pname]) for pname in self._user_names]
        return np.concatenate(parts).astype(np.float64) if parts else np.zeros(0)

    def _call(self, owner: str, field: str, fn, t, x, u, p, out):
        try:
            fn(t, x, u, p, out)
        except ODEError as exc:
            what = "values" if exc.code in (RHS_WIDTH, OUTPUT_WIDTH) else "a value"
            raise ValueError(f"{owner} {field}: returned {exc.index} {what}, expected {int(exc.value)} "
                             f"({'the state x0 has' if field != 'output' else 'outputs ='} {int(exc.value)})") from None
        except IndexError as exc:  # numba's bounds checks (NUMBA_BOUNDSCHECK=1) catch the overrun themselves
            target, sized_by = ("dx", "x0") if field == "derivative" else ("y", "outputs")
            raise ValueError(
                f"{owner} {field} wrote past the end of {target}, which has {out.size} entries ({sized_by}), "
                f"or indexed past x ({self.n}), u ({self.m}) or p ({p.size}): IndexError: {exc}") from exc
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(
                f"{owner} {field}: calling {field}(t, x, u, p, {'dx' if field == 'derivative' else 'y'}) with "
                f"t = 0.0, x = x0 ({self.n}), u = zeros({self.m}), p ({p.size} values) failed: "
                f"{type(exc).__name__}: {first}") from exc

    def _probe(self, owner: str, x0: np.ndarray, p: np.ndarray) -> None:
        """Run the user's functions once at (0, x0, 0, p) and check what they write (module docstring)."""
        u = np.zeros(self.m)
        checks = [("derivative", self._derivative, self.n, "dx", "x0")]
        if self._output_fn is not None:
            checks.append(("output", self._output_fn, self.q, "y", "outputs"))
        for field, fn, width, target, sized_by in checks:
            results = []
            for sentinel in _SENTINELS:
                buf = np.full(width + _GUARD, sentinel)
                x = x0.copy()
                self._call(owner, field, fn, 0.0, x, u, p, buf[:width])
                if np.any(buf[width:] != sentinel):
                    raise ValueError(
                        f"{owner} {field} wrote past the end of {target}, which has {width} entries "
                        f"({sized_by}); check the width of what it writes")
                if not np.array_equal(x, x0):
                    raise ValueError(f"{owner} {field} changed its argument x; it must write {target} only")
                results.append(buf[:width].copy())
            unwritten = np.flatnonzero((results[0] == _SENTINELS[0]) & (results[1] == _SENTINELS[1]))
            if unwritten.size:
                raise ValueError(
                    f"{owner} {field} left {target}[{', '.join(map(str, unwritten))}] unwritten; it must write all "
                    f"{width} entries ({sized_by})")
        if self._output_fn is not None and self.m and not self.feedthrough_declared:
            y0, y1 = np.zeros(self.q), np.zeros(self.q)
            self._call(owner, "output", self._output_fn, 0.0, x0.copy(), u, p, y0)
            self._call(owner, "output", self._output_fn, 0.0, x0.copy(), np.full(self.m, 0.7310585786), p, y1)
            if not np.array_equal(y0, y1, equal_nan=True):
                raise ValueError(
                    f"{owner} output reads u (its value changes with u), but feedthrough is False; "
                    "pass feedthrough=True")

    # -- the contract ---------------------------------------------------------------------------

    @property
    def output(self):
        return self._kernel_pair[0]

    @property
    def update(self):
        return self._kernel_pair[1]

    def pack_params(self, values, dt):
        owner = f"ODE {self.label!r}"
        substeps = values["substeps"]
        if np.ndim(substeps) != 0 or not float(substeps).is_integer() or not 1 <= float(substeps) <= _MAX_SUBSTEPS:
            raise ValueError(f"{owner} substeps must be a positive integer (at most {_MAX_SUBSTEPS:,}), "
                             f"got {np.asarray(substeps).tolist()!r}")
        T = self.period(dt)
        n_sub = float(substeps)
        user = self._flat_user(values)
        return _ODE_PARAMS.pack(dims={"npu": user.size}, user=user, dt=float(dt), h=T / n_sub, substeps=n_sub,
                                serial=float(self.serial))

    # -- analysis ------------------------------------------------------------------------------

    def jacobians(self, x, u=None, t: float = 0.0, *, params=None, output: bool = False, step: float = 1e-6):
        """The continuous Jacobians at ``(t, x, u)`` by central differences of the user's functions.

        ``A = df/dx`` (n x n) and ``B = df/du`` (n x m); with ``output=True`` also
        ``C = dg/dx`` (q x n) and ``D = dg/du`` (q x m). ``params``: a dict of the
        user's parameters to use instead of the declared ones. The step for
        variable ``v_j`` is ``step * max(|v_j|, 1e-3)`` in its own units; the
        error is of order step^2 times the third derivative (plus rounding,
        about eps / step).
        """
        owner = f"ODE {self.label!r}"
        x = as_float_array(f"{owner} jacobians x", x)
        if x.shape != (self.n,):
            raise ValueError(f"{owner} jacobians x must have shape ({self.n},), got {x.shape}")
        u = np.zeros(self.m) if u is None else np.atleast_1d(as_float_array(f"{owner} jacobians u", u)).ravel()
        if u.shape != (self.m,):
            raise ValueError(f"{owner} jacobians u must have {self.m} entries, got {u.size}")
        if not (np.isfinite(step) and step > 0):
            raise ValueError(f"{owner} jacobians step must be a positive relative step, got {step!r}")
        values = dict(self.params)
        for pname, value in (params or {}).items():
            if pname not in self._user_names:
                raise ValueError(f"{owner} jacobians: unknown parameter {pname!r}; parameters: {self._user_names}")
            values[pname] = as_float_array(f"{owner} parameter {pname!r}", value, shape=values[pname].shape)
        p = self._flat_user(values)
        t = float(t)

        def f(xv, uv):
            dx = np.zeros(self.n)
            self._derivative(t, xv, uv, p, dx)
            return dx

        def g(xv, uv):
            if self._output_fn is None:
                return xv.copy()
            y = np.zeros(self.q)
            self._output_fn(t, xv, uv, p, y)
            return y

        def central(fn, rows):
            v0 = np.concatenate([x, u])
            J = np.zeros((rows, v0.size))
            for j in range(v0.size):
                hj = step * max(abs(v0[j]), 1e-3)
                vp, vm = v0.copy(), v0.copy()
                vp[j] += hj
                vm[j] -= hj
                J[:, j] = (fn(vp[:self.n], vp[self.n:]) - fn(vm[:self.n], vm[self.n:])) / (2.0 * hj)
            return J[:, :self.n], J[:, self.n:]

        A, B = central(f, self.n)
        if not output:
            return A, B
        C, D = central(g, self.q)
        return A, B, C, D

    # -- the helper for plain right-hand sides -------------------------------------------------

    @classmethod
    def from_function(cls, rhs, x0, *, inputs: int = 0, substeps: int = 1, method: str = "rk4", output=None,
                      params=None, feedthrough: bool = False, positions: int | None = None,
                      label: str | None = None, **kw) -> "ODE":
        """An ODE block from a plain right-hand side ``rhs(t, x, u) -> dx`` (``rhs(t, x, u, p)`` with params).

        ``rhs`` returns ``dx/dt`` as a tuple of n floats or a 1-D array of n values,
        n the size of ``x0``; it must be numba-compilable and is compiled once. A
        tuple costs nothing; an array is allocated at every evaluation (four per
        RK4 step; about 2.4x the time of a tuple for a 4-state system).
        ``output(t, x, u)`` (``output(t, x, u, p)`` with params) optionally returns
        ``y``; without it ``y = x``. The input port is ``u`` (width ``inputs``), the
        output port ``y``. Other arguments as :class:`ODE`. Example (a pendulum,
        angle in rad and rate in rad/s)::

            def pendulum(t, x, u):
                return np.array([x[1], -9.81 * np.sin(x[0])])

            d = Diagram(dt=0.01)
            d.add("pendulum", ODE.from_function(pendulum, x0=[1.0, 0.0], substeps=4))
            res = d.compile().run(duration=10.0)
        """
        name = label or getattr(getattr(rhs, "py_func", rhs), "__name__", "ode")
        owner = f"ODE {name!r}"
        x0_arr = np.atleast_1d(as_float_array(f"{owner} x0", x0))
        if x0_arr.ndim != 1 or x0_arr.size == 0:
            raise ValueError(f"{owner} x0 must be a non-empty 1-D vector, got shape {np.shape(x0)}")
        n = x0_arr.size
        with_p = params is not None
        want = 4 if with_p else 3
        for field, fn in (("rhs", rhs), ("output", output)):
            if fn is None:
                continue
            arity = _arity(fn)
            if arity is not None and arity != want:
                form = "(t, x, u, p)" if with_p else "(t, x, u)"
                hint = " (params were given)" if with_p else (" (p needs params=...)" if arity == 4 else "")
                raise ValueError(f"{owner} {field} takes {arity} arguments, expected {form}{hint}")
        rhs_j = jit_user_function(owner, "rhs", rhs)
        m = checks.count(f"{owner} inputs", inputs, 0)
        derivative = cls._wrapped(owner, name, "rhs", rhs_j, n, with_p, x0_arr, m, params, _wrap_rhs)
        out_fn, q = None, None
        if output is not None:
            out_j = jit_user_function(owner, "output", output)
            q = cls._returned_width(owner, "output", out_j, x0_arr, m, params, with_p)
            out_fn = cls._wrapped(owner, name, "output", out_j, q, with_p, x0_arr, m, params, _wrap_output)
        return cls(derivative, x0_arr, inputs=m, output=out_fn, outputs=q, feedthrough=feedthrough, params=params,
                   substeps=substeps, method=method, positions=positions, label=name, **kw)

    @staticmethod
    def _returned_width(owner, field, fn, x0, m, params, with_p) -> int:
        p = ODE._user_flat_for_probe(owner, params)
        args = (0.0, x0.copy(), np.zeros(m)) + ((p,) if with_p else ())
        try:
            r = fn(*args)
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"{owner} {field}: calling it with t = 0.0, x = x0, u = zeros({m}) failed: "
                             f"{type(exc).__name__}: {first}") from exc
        expected = "a tuple of floats or a non-empty 1-D array of numbers"
        if hasattr(r, "keys") or isinstance(r, (str, bytes)):
            kind = "a dict" if hasattr(r, "keys") else f"a {type(r).__name__}"
            raise ValueError(f"{owner} {field} must return {expected} (one value per entry), got {kind}: {r!r}")
        try:
            r = np.asarray(r, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{owner} {field} must return {expected}, got {type(r).__name__} {r!r}") from exc
        if r.ndim != 1 or r.size == 0:
            raise ValueError(f"{owner} {field} must return a non-empty 1-D array, got shape {r.shape}")
        return r.size

    @staticmethod
    def _user_flat_for_probe(owner, params) -> np.ndarray:
        values = ODE._user_params(owner, params)
        parts = [np.ravel(v) for v in values.values()]
        return np.concatenate(parts).astype(np.float64) if parts else np.zeros(0)

    @staticmethod
    def _wrapped(owner, label, field, fn, width, with_p, x0, m, params, wrap):
        if field == "rhs":
            got = ODE._returned_width(owner, field, fn, x0, m, params, with_p)
            if got != width:
                raise ValueError(f"{owner} rhs returned {got} values, but x0 has {width} entries; "
                                 "the state and dx/dt must have the same size")
        key = (id(fn), field, width, with_p, label)
        memo = _wrapper_cache.get(key)
        if memo is not None and memo[0] is fn:
            return memo[1]
        wrapped = wrap(fn, width, with_p, label)
        _wrapper_cache[key] = (fn, wrapped)
        return wrapped

    def __repr__(self) -> str:
        return (f"ODE({self.label!r}: n={self.n}, inputs={self.m}, outputs={self.q}, method={self.method!r}, "
                f"substeps={int(self.params['substeps'])}, rate={self.rate})")
