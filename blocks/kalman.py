"""A discrete Kalman filter block, time-varying (Joseph form) or steady-state.

The model, with ``w ~ N(0, Q)`` and ``v ~ N(0, R)`` white and independent::

    x[k+1] = A x[k] + B u[k] + w[k]
    z[k]   = C x[k] + D u[k] + v[k]

One tick ``k`` of :class:`KalmanFilter` (filterpy's ``predict(u=u[k-1])`` then
``update(z[k])``), with ``x+[-1] = x0``, ``P+[-1] = P0`` and ``u[-1] = 0``::

    predict   x-[k] = A x+[k-1] + B u[k-1]                      (K1)
              P-[k] = A P+[k-1] A' + Q                          (K2)
    update    e[k]  = z[k] - C x-[k] - D u[k]       innovation  (K3)
              S     = C P-[k] C' + R = L L'         Cholesky    (K4)
              K     = P-[k] C' S^-1                 gain        (K5)
              x+[k] = x-[k] + K e[k]                            (K6)
              P+[k] = (I - K C) P-[k] (I - K C)' + K R K'       (K7, Joseph form)

So tick 0 predicts from ``x0``, ``P0`` with zero input and then uses ``z[0]``.
The outputs at tick ``k`` are ``x = x+[k]``, ``P = P+[k]`` (row-major) and
``innovation = e[k]``: ``z`` feeds through to them, and ``u`` does not unless
``D`` is given (``u[k]`` enters only the next tick's prediction), so a loop of
estimator, controller, plant and sensor has no algebraic loop.

Numerics: ``S`` is factored by an explicit Cholesky decomposition and ``K``
found by two triangular solves per row (no ``np.linalg`` in the kernels, no
LAPACK call in the loop); the Joseph form (K7) keeps ``P`` positive
semi-definite under rounding, and every symmetric product is computed on its
upper triangle and mirrored, so ``P`` is exactly symmetric at every tick. A
Cholesky pivot that is not positive (``S`` not positive definite, e.g. ``R = 0``
with a ``C`` of dependent rows) stops the run with a ``ValueError``.

``steady_state=True``: the gain is the limit of (K5), ``K = P C' (C P C' + R)^-1``
with ``P`` the stabilizing solution of the discrete algebraic Riccati equation
``P = A P A' - A P C' (C P C' + R)^-1 C P A' + Q`` (``scipy.linalg.solve_discrete_are``,
recomputed on ``set_param``); only (K1), (K3) and (K6) run, the output ``P`` is
the constant ``(I - K C) P (I - K C)' + K R K'`` and the block keeps no
covariance state. python-control's ``dlqe`` returns the predictor gain ``A K``.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.linalg import solve_discrete_are

from . import checks
from .base import Block
from .layout import Fields
from .lti import check_model_period, check_state_space, model_state_space

__all__ = ["KalmanFilter"]

_HEADER = Fields("KalmanFilter parameter header", ("n", 1), ("m", 1), ("q", 1), ("steady", 1), ("has_d", 1))
_MATRICES = Fields("KalmanFilter matrices", ("A", ("n", "n")), ("B", ("n", "m")), ("C", ("q", "n")),
                   ("D", ("q", "m")), ("Q", ("n", "n")), ("R", ("q", "q")), ("gain", ("n", "q")),
                   ("P_steady", ("n", "n")))
_STATE = Fields("KalmanFilter state", ("x", "n"), ("P", "nP"), ("u_prev", "m"), ("scratch", "s"))
_SCRATCH = Fields("KalmanFilter scratch", ("x_prior", "n"), ("P_prior", ("n", "n")), ("S", ("q", "q")),
                  ("PCt", ("n", "q")), ("K", ("n", "q")), ("IKC", ("n", "n")), ("work", ("n", "n")),
                  ("x_post", "n"), ("P_post", ("n", "n")))
_OUTPUTS = Fields("KalmanFilter outputs", ("x", "n"), ("P", ("n", "n")), ("innovation", "q"))
_PARAMS = Fields("KalmanFilter parameters", ("header", _HEADER), ("state", _STATE.header()),
                 ("scratch", _SCRATCH.header()), ("outputs", _OUTPUTS.header()), ("matrices", _MATRICES.header()),
                 ("values", None))
_P = _PARAMS.at


def _scratch_size(n: int, q: int) -> int:
    """Entries of the scratch state (:data:`_SCRATCH` for these sizes)."""
    return _SCRATCH.resolve(n=n, q=q).size


@njit(cache=True)
def _kf_output(k, x, u, p, y):
    n = int(p[_P.header.n])
    m = int(p[_P.header.m])
    q = int(p[_P.header.q])
    pa = _P.values
    pb = pa + int(p[_P.matrices.B])
    pc = pa + int(p[_P.matrices.C])
    pd = pa + int(p[_P.matrices.D])
    pq = pa + int(p[_P.matrices.Q])
    pr = pa + int(p[_P.matrices.R])
    pk = pa + int(p[_P.matrices.gain])
    pps = pa + int(p[_P.matrices.P_steady])
    sp = int(p[_P.state.P])
    su = int(p[_P.state.u_prev])
    xp = int(p[_P.state.scratch])
    Pp = xp + int(p[_P.scratch.P_prior])
    Sq = xp + int(p[_P.scratch.S])
    PCt = xp + int(p[_P.scratch.PCt])
    Kg = xp + int(p[_P.scratch.K])
    IKC = xp + int(p[_P.scratch.IKC])
    W = xp + int(p[_P.scratch.work])
    xpost = xp + int(p[_P.scratch.x_post])
    Ppost = xp + int(p[_P.scratch.P_post])
    yP = int(p[_P.outputs.P])
    ye = int(p[_P.outputs.innovation])
    uz = m                      # z follows u in the inputs
    steady = p[_P.header.steady] != 0.0
    has_d = p[_P.header.has_d] != 0.0
    # (K1)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += p[pa + i * n + j] * x[j]
        for j in range(m):
            acc += p[pb + i * m + j] * x[su + j]
        x[xp + i] = acc
    # (K3)
    for a in range(q):
        acc = u[uz + a]
        for j in range(n):
            acc -= p[pc + a * n + j] * x[xp + j]
        if has_d:
            for j in range(m):
                acc -= p[pd + a * m + j] * u[j]
        y[ye + a] = acc
    if steady:
        for i in range(n):
            acc = x[xp + i]
            for a in range(q):
                acc += p[pk + i * q + a] * y[ye + a]
            x[xpost + i] = acc
            y[i] = acc
        for i in range(n * n):
            y[yP + i] = p[pps + i]
        return
    # (K2): W = A P, P- = W A' + Q on the upper triangle, mirrored
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for l in range(n):
                acc += p[pa + i * n + l] * x[sp + l * n + j]
            x[W + i * n + j] = acc
    for i in range(n):
        for j in range(i, n):
            acc = p[pq + i * n + j]
            for l in range(n):
                acc += x[W + i * n + l] * p[pa + j * n + l]
            x[Pp + i * n + j] = acc
            x[Pp + j * n + i] = acc
    # PCt = P- C', S = C PCt + R (upper, mirrored)
    for i in range(n):
        for a in range(q):
            acc = 0.0
            for j in range(n):
                acc += x[Pp + i * n + j] * p[pc + a * n + j]
            x[PCt + i * q + a] = acc
    for a in range(q):
        for b in range(a, q):
            acc = p[pr + a * q + b]
            for i in range(n):
                acc += p[pc + a * n + i] * x[PCt + i * q + b]
            x[Sq + a * q + b] = acc
            x[Sq + b * q + a] = acc
    # (K4): S = L L' in place (L in the lower triangle)
    for j in range(q):
        d = x[Sq + j * q + j]
        for l in range(j):
            d -= x[Sq + j * q + l] * x[Sq + j * q + l]
        if not d > 0.0:
            raise ValueError("KalmanFilter: the innovation covariance C P C' + R is not positive definite")
        d = np.sqrt(d)
        x[Sq + j * q + j] = d
        for i in range(j + 1, q):
            acc = x[Sq + i * q + j]
            for l in range(j):
                acc -= x[Sq + i * q + l] * x[Sq + j * q + l]
            x[Sq + i * q + j] = acc / d
    # (K5): row i of K solves L L' K[i]' = PCt[i]'
    for i in range(n):
        for a in range(q):
            acc = x[PCt + i * q + a]
            for l in range(a):
                acc -= x[Sq + a * q + l] * x[Kg + i * q + l]
            x[Kg + i * q + a] = acc / x[Sq + a * q + a]
        for a in range(q - 1, -1, -1):
            acc = x[Kg + i * q + a]
            for l in range(a + 1, q):
                acc -= x[Sq + l * q + a] * x[Kg + i * q + l]
            x[Kg + i * q + a] = acc / x[Sq + a * q + a]
    # (K6)
    for i in range(n):
        acc = x[xp + i]
        for a in range(q):
            acc += x[Kg + i * q + a] * y[ye + a]
        x[xpost + i] = acc
        y[i] = acc
    # (K7): IKC = I - K C, W = IKC P-, PCt <- K R; P+ = W IKC' + (K R) K' (upper, mirrored)
    for i in range(n):
        for j in range(n):
            acc = 1.0 if i == j else 0.0
            for a in range(q):
                acc -= x[Kg + i * q + a] * p[pc + a * n + j]
            x[IKC + i * n + j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for l in range(n):
                acc += x[IKC + i * n + l] * x[Pp + l * n + j]
            x[W + i * n + j] = acc
    for i in range(n):
        for a in range(q):
            acc = 0.0
            for b in range(q):
                acc += x[Kg + i * q + b] * p[pr + b * q + a]
            x[PCt + i * q + a] = acc
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for l in range(n):
                acc += x[W + i * n + l] * x[IKC + j * n + l]
            for a in range(q):
                acc += x[PCt + i * q + a] * x[Kg + j * q + a]
            x[Ppost + i * n + j] = acc
            x[Ppost + j * n + i] = acc
    for i in range(n * n):
        y[yP + i] = x[Ppost + i]


@njit(cache=True)
def _kf_update(k, x, u, p):
    n = int(p[_P.header.n])
    m = int(p[_P.header.m])
    sp = int(p[_P.state.P])
    su = int(p[_P.state.u_prev])
    s0 = int(p[_P.state.scratch])
    xpost = s0 + int(p[_P.scratch.x_post])
    Ppost = s0 + int(p[_P.scratch.P_post])
    for i in range(n):
        x[i] = x[xpost + i]
    if p[_P.header.steady] == 0.0:
        for i in range(n * n):
            x[sp + i] = x[Ppost + i]
    for j in range(m):
        x[su + j] = u[j]


def _steady_state(owner: str, A, C, Q, R):
    """(K, P+) of the steady-state filter: gain (n x q) and the posterior covariance."""
    try:
        P = solve_discrete_are(A.T, C.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"{owner} steady_state: the discrete Riccati equation has no stabilizing solution for "
                         f"these A, C, Q, R ({exc}); is (A, C) detectable and R positive definite?") from exc
    S = C @ P @ C.T + R
    K = np.linalg.solve(S.T, (P @ C.T).T).T
    IKC = np.eye(A.shape[0]) - K @ C
    Ppost = IKC @ P @ IKC.T + K @ R @ K.T
    Ppost = 0.5 * (Ppost + Ppost.T)
    if not (np.isfinite(K).all() and np.isfinite(Ppost).all()):
        raise ValueError(f"{owner} steady_state: the Riccati gain is not finite (K = {K.tolist()})")
    return K, Ppost


class KalmanFilter(Block):
    """A discrete Kalman filter: estimate ``x`` of ``x[k+1] = A x + B u + w``, ``z = C x + D u + v``.

    Equations (K1)-(K7) and the timing are in the module docstring: at tick k
    the filter predicts with ``u[k-1]`` (zero at tick 0, from ``x0``, ``P0``) and
    corrects with this tick's ``z[k]``, in the Joseph form.

    Args:
        A (n x n), B (n x m, or None: no input ``u``), C (q x n): the model, on the
            block's own samples (one step is the block's period).
        Q (n x n), R (q x q): process and measurement noise covariances, symmetric
            positive semi-definite (a scalar s is s I, a vector its diagonal).
        x0 (n, default 0), P0 (n x n, default I; symmetric PSD): the estimate before tick 0.
        D (q x m, needs B): measurement feedthrough; ``u[k]`` then feeds ``x`` and ``innovation``.
        steady_state: use the constant Riccati gain (module docstring); no covariance state.
        rate, offset, sample_time: as every block.

    Ports: inputs ``u`` (m, when B is given) and ``z`` (q); outputs ``x`` (n, the
    estimate after this tick's measurement), ``P`` (n*n, its covariance, row-major)
    and ``innovation`` (q). Direct feedthrough from ``z`` (and from ``u`` with D)
    to ``x`` and ``innovation``. Parameters ``A``, ``B``, ``C``, ``D``, ``Q``, ``R``
    (changeable by ``set_param``, same shapes). States ``x``, ``P``, ``u_prev`` and
    ``scratch`` (work space the output fills and the update reads).
    """

    output = staticmethod(_kf_output)
    update = staticmethod(_kf_update)

    def __init__(self, A, B, C, Q, R, x0=None, P0=None, D=None, steady_state: bool = False, **kw):
        super().__init__(**kw)
        owner = "KalmanFilter"
        if not isinstance(steady_state, (bool, np.bool_)):
            raise ValueError(f"{owner} steady_state must be True or False, got {steady_state!r}")
        self.steady_state = bool(steady_state)
        A0 = checks.finite_array(f"{owner} A", A)
        if A0.ndim == 0:
            A0 = A0.reshape(1, 1)
        if A0.ndim != 2 or A0.shape[0] != A0.shape[1] or A0.size == 0:
            raise ValueError(f"{owner} A must be a non-empty square matrix, got shape {A0.shape}")
        n = A0.shape[0]
        if B is None and D is not None:
            raise ValueError(f"{owner} D must be None when B is None (without B there is no input u), got D={D!r}")
        self.has_input = B is not None
        B = np.zeros((n, 0)) if B is None else B
        A, B, C, D = check_state_space(owner, A0, B, C, D)
        if self.has_input and B.shape[1] == 0:
            raise ValueError(f"{owner} B must have at least one column (or be None for no input), got shape {B.shape}")
        self._d_feeds_through = bool(np.any(D != 0.0))
        m, q = B.shape[1], C.shape[0]
        if q == 0:
            raise ValueError(f"{owner} C must have at least one row (one measurement), got shape {C.shape}")
        self.n, self.m, self.q = n, m, q
        Q = checks.symmetric_positive_semidefinite(f"{owner} Q", Q, n, tol=1e-12)
        R = checks.symmetric_positive_semidefinite(f"{owner} R", R, q, tol=1e-12)
        x0 = np.zeros(n) if x0 is None else checks.finite_array(f"{owner} x0", x0).reshape(-1)
        if x0.size != n:
            raise ValueError(f"{owner} x0 must have {n} entries (the order of A), got {x0.size}")
        if self.steady_state:
            if P0 is not None:
                raise ValueError(f"{owner} P0 must be None with steady_state=True (the steady-state filter keeps no "
                                 f"covariance), got {P0!r}")
            P0 = np.zeros((n, n))
        else:
            P0 = np.eye(n) if P0 is None else checks.symmetric_positive_semidefinite(f"{owner} P0", P0, n, tol=1e-12)
        self._model_dt = None
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D), ("Q", Q), ("R", R)):
            self.declare_param(name, value, finite=True)
        if self.has_input:
            self.declare_input("u", m)
        self.declare_input("z", q)
        _OUTPUTS.resolve(n=n, q=q).declare_outputs(self)
        pairs = [("z", "x"), ("z", "innovation")]
        if self._d_feeds_through:
            pairs += [("u", "x"), ("u", "innovation")]
        self.declare_direct_feedthrough(*pairs)
        self._dims = dict(n=n, m=m, q=q, nP=0 if self.steady_state else n * n, s=_scratch_size(n, q))
        _STATE.resolve(**self._dims).declare_states(self, x=x0, P=P0 if not self.steady_state else np.zeros(0),
                                                    u_prev=np.zeros(m), scratch=np.zeros(self._dims["s"]))
        self.pack_params(self.params, None)

    @classmethod
    def from_model(cls, sys, Q, R, **kw) -> "KalmanFilter":
        """The filter of a discrete python-control ``StateSpace``/``TransferFunction`` or scipy ``dlti``.

        ``A``, ``B``, ``C``, ``D`` come from the model (``D`` only when nonzero; ``B`` only when
        the model has inputs). The model's ``dt`` must equal the block's period: checked
        when the diagram compiles (a ``dt`` of True, "unspecified", matches any period).
        Other keywords as :class:`KalmanFilter`.
        """
        A, B, C, D, dt = model_state_space("KalmanFilter.from_model sys", sys)
        if dt is None:
            raise ValueError("KalmanFilter.from_model sys must be a discrete-time model (dt > 0 or True), got a "
                             "continuous one; discretize it first (control.sample_system or scipy's to_discrete)")
        for name in ("A", "B", "C", "D"):
            if name in kw:
                raise ValueError(f"KalmanFilter.from_model: {name} comes from the model; do not pass it")
        block = cls(A, B if B.shape[1] else None, C, Q, R, D=D if B.shape[1] and np.any(D != 0.0) else None, **kw)
        block._model_dt = dt
        return block

    def configure(self, dt):
        check_model_period(self, dt)

    def pack_params(self, values, dt):
        owner = "KalmanFilter"
        n, m, q = self.n, self.m, self.q
        B = values["B"]
        A, B, C, D = check_state_space(owner, values["A"], B if B.size else np.zeros((n, 0)), values["C"],
                                       values["D"] if values["D"].size else np.zeros((q, m)))
        if A.shape != (n, n) or B.shape != (n, m) or C.shape != (q, n):
            raise ValueError(f"{owner} A, B, C must keep their shapes {(n, n)}, {(n, m)}, {(q, n)}")
        if not self._d_feeds_through and np.any(D != 0.0):
            raise ValueError(f"{owner} D became nonzero, but the block was built without it (no feedthrough "
                             "from u); make a new block with D")
        Q = checks.symmetric_positive_semidefinite(f"{owner} Q", values["Q"], n, tol=1e-12)
        R = checks.symmetric_positive_semidefinite(f"{owner} R", values["R"], q, tol=1e-12)
        if self.steady_state:
            K, Pss = _steady_state(owner, A, C, Q, R)
        else:
            K, Pss = np.zeros((n, q)), np.zeros((n, n))
        dims = self._dims
        header = _HEADER.pack(n=n, m=m, q=q, steady=float(self.steady_state), has_d=float(self._d_feeds_through))
        values = _MATRICES.resolve(n=n, m=m, q=q).pack(A=A, B=B, C=C, D=D, Q=Q, R=R, gain=K, P_steady=Pss)
        return _PARAMS.pack(header=header, state=_STATE.bases(**dims), scratch=_SCRATCH.bases(n=n, q=q),
                            outputs=_OUTPUTS.bases(n=n, q=q), matrices=_MATRICES.bases(n=n, m=m, q=q), values=values)

    def gain(self, dt: float | None = None) -> np.ndarray:
        """The steady-state gain ``K`` (n x q) of (K5); ValueError for a time-varying filter."""
        if not self.steady_state:
            raise ValueError("KalmanFilter.gain(): the gain of a time-varying filter changes every tick; "
                             "read it from P, or build the filter with steady_state=True")
        A, C, Q, R = (np.atleast_2d(self.params[nm]) for nm in "ACQR")
        return _steady_state("KalmanFilter", A, C, Q, R)[0]
