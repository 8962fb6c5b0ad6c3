"""W1 and W2 in the peer frameworks: bdsim, PathSim and python-control.

Every function returns the workload's recorded signal (see
:mod:`benchmarks.workloads`) aligned sample for sample with
:func:`benchmarks.hand_fused.w1_hand_fused` / ``w2_hand_fused``: element ``k``
is tick ``k`` (``t = k DT``), ``k = 0 .. n_ticks-1``.

Two forms per peer and workload:

* ``prepare_<workload>_<peer>([n_blocks]) -> run`` builds the peer's model
  once and returns ``run(n_ticks) -> trajectory`` (a fresh simulation from
  zero state on every call), so that build and run can be timed separately;
* ``<workload>_<peer>(n_ticks[, n_blocks])`` builds and runs in one go.

W2 functions take an optional ``tap`` (block index, default the last block)
to record an intermediate block instead.  Block ``j`` of an N-chain equals
the last block of a ``(j + 1)``-chain, which makes agreement checkable at
large N where the last output is still (numerically) zero after the few
ticks a slow peer can afford.

How each peer expresses the workloads (all linear, all exact):

bdsim 1.4.0
    One ``bd.clock(DT)``; plant, moving average, PID and each low-pass are
    ``LTI_SS_S`` clocked state-space blocks (``D`` allowed, so the moving
    average and the PID have feedthrough as in the workload); the error is a
    ``SUM("+-")`` and the sine a ``WAVEFORM("sine")``.  bdsim evaluates the
    diagram at ``t = 0`` (no state update) and then at each clock tick, the
    first one at ``t = T``; each tick evaluates all outputs from the state
    before it, then updates every clocked state (the synchronous two-phase
    tick).  (Run with ``checkfinite=False``, about 6 % faster, same
    numbers.)  So sample ``k`` of the workload is bdsim's evaluation at
    ``t = (k + 1) T``: the sine's phase is shifted by one tick
    (``phase = F_REF T`` cycles, i.e. ``sin(2 pi f (t - T))``) and the watched
    signal is read from index 1.

PathSim 0.27.1
    Plant, PID and low-passes are ``DiscreteStateSpace`` blocks, the moving
    average a 40-coefficient ``FIR``, the error an ``Adder("+-")``, the sine a
    ``SinusoidalSource``, the recording a ``Scope``; all discrete blocks share
    period ``T`` and phase 0.  A PathSim discrete block computes its output
    and its state update in one scheduled event, reading its input as it is
    at that moment; simultaneous events fire in the order the blocks were
    given to the ``Simulation``, each followed by a re-evaluation of the
    algebraic graph.  The blocks are therefore listed upstream first
    (plant, moving average, PID; source to sink in W2).  In W1 the plant's
    event comes first and sees only the PID output of the previous tick, so
    to produce ``y[k]`` at tick ``k`` it is given the one-step-ahead output
    ``C' = C Ad``, ``D' = C Bd``: it holds ``x[k-1]`` and receives
    ``u[k-1]``, and ``C Ad x[k-1] + C Bd u[k-1] = C x[k] = y[k]`` (with
    ``x[-1] = 0``, ``u[-1] = 0`` consistent with ``x[0] = 0``).  Cost per
    tick grows as N^2 in W2 (every event re-evaluates the whole graph).

python-control 0.10.2
    Each block is a discrete ``control.ss(A, B, C, D, DT)`` with named
    signals (the error a ``summing_junction``), joined by
    ``control.interconnect`` (a ``LinearICSystem``) and simulated by
    ``control.input_output_response`` on the time grid ``k DT`` exactly
    (``t_eval`` must be spaced exactly by ``dt``); the sine is given as the
    input array.  ``input_output_response`` simulates an interconnected
    system through its subsystems, resolving the feedthrough chain by
    repeated passes each step (N^2 per tick in W2); building the
    interconnection is itself O(N^2) or worse (about 10 s for N = 100).
    ``flatten=True`` instead simulates the equivalent single
    ``control.StateSpace(sys.A, sys.B, sys.C, sys.D, DT)`` -- same
    function, much faster, offered for comparison.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from typing import Callable

import numpy as np

from benchmarks import workloads as W

__all__ = [
    "w1_bdsim", "w2_bdsim", "w1_pathsim", "w2_pathsim",
    "w1_control", "w2_control",
    "prepare_w1_bdsim", "prepare_w2_bdsim",
    "prepare_w1_pathsim", "prepare_w2_pathsim",
    "prepare_w1_control", "prepare_w2_control",
    "PEERS",
]

Runner = Callable[[int], np.ndarray]


@contextlib.contextmanager
def _quiet():
    """Silence a peer's console chatter (banners, run reports)."""
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _tap(n_blocks: int, tap: int | None) -> int:
    """Index of the recorded W2 block: the last one unless ``tap`` is given."""
    if n_blocks < 1:
        raise ValueError("n_blocks must be >= 1")
    if tap is None:
        return n_blocks - 1
    if not 0 <= tap < n_blocks:
        raise ValueError(f"tap {tap} outside 0..{n_blocks - 1}")
    return tap


def _check_len(y: np.ndarray, n_ticks: int, who: str) -> np.ndarray:
    y = np.asarray(y, dtype=float).reshape(-1)
    if len(y) < n_ticks:
        raise RuntimeError(f"{who}: recorded {len(y)} samples, expected {n_ticks}")
    return y[:n_ticks].copy()


# =========================================================================== bdsim
_BDSIM = None


def _bdsim():
    """One shared BDSim instance (loading its block library takes a while)."""
    global _BDSIM
    if _BDSIM is None:
        import bdsim
        with _quiet():
            _BDSIM = bdsim.BDSim(banner=False, toolboxes=False, sysargs=False,
                                 graphics=False, animation=False,
                                 progress=False, quiet=True)
    return _BDSIM


def _bdsim_runner(sim, bd, watched, who) -> Runner:
    def run(n_ticks: int) -> np.ndarray:
        with _quiet():
            out = sim.run(bd, T=n_ticks * W.DT, watch=[watched],
                          checkfinite=False)
        # index 0 is bdsim's evaluation at t = 0 (before the first tick)
        return _check_len(np.asarray(out.y)[1:, 0], n_ticks, who)
    return run


def prepare_w1_bdsim() -> Runner:
    sim = _bdsim()
    bd = sim.blockdiagram()
    clk = bd.clock(W.DT, "s")
    Ad, Bd, C, _ = W.plant_discrete()
    ref = bd.WAVEFORM(wave="sine", freq=W.F_REF, phase=W.F_REF * W.DT,
                      name="ref")
    plant = bd.LTI_SS_S(clk, A=Ad, B=Bd, C=C, name="plant")
    A, B, Cm, Dm = W.moving_average_ss()
    ma = bd.LTI_SS_S(clk, A=A, B=B, C=Cm, D=Dm, name="ma")
    err = bd.SUM("+-", name="err")
    A, B, Cp, Dp = W.pid_ss()
    pid = bd.LTI_SS_S(clk, A=A, B=B, C=Cp, D=Dp, name="pid")
    bd.connect(ref, err[0])
    bd.connect(plant, ma)
    bd.connect(ma, err[1])
    bd.connect(err, pid)
    bd.connect(pid, plant)
    with _quiet():
        bd.compile()
    return _bdsim_runner(sim, bd, plant, "bdsim W1")


def prepare_w2_bdsim(n_blocks: int, tap: int | None = None) -> Runner:
    tap = _tap(n_blocks, tap)
    sim = _bdsim()
    bd = sim.blockdiagram()
    clk = bd.clock(W.DT, "s")
    A, B, C, D = W.lowpass_ss()
    prev = bd.WAVEFORM(wave="sine", freq=W.F_REF, phase=W.F_REF * W.DT,
                       name="src")
    for i in range(n_blocks):
        lp = bd.LTI_SS_S(clk, A=A, B=B[:, 0], C=C[0], D=D[0], name=f"lp{i}")
        bd.connect(prev, lp)
        prev = lp
        if i == tap:
            watched = lp
    with _quiet():
        bd.compile()
    return _bdsim_runner(sim, bd, watched, f"bdsim W2 N={n_blocks}")


def w1_bdsim(n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W1 plant position in bdsim, shape ``(n_ticks,)``."""
    return prepare_w1_bdsim()(n_ticks)


def w2_bdsim(n_blocks: int, n_ticks: int = W.N_TICKS,
             tap: int | None = None) -> np.ndarray:
    """W2 last-block (or block ``tap``) output in bdsim, shape ``(n_ticks,)``."""
    return prepare_w2_bdsim(n_blocks, tap)(n_ticks)


# =========================================================================== PathSim
def _pathsim_runner(blocks, connections, scope, who) -> Runner:
    from pathsim import Simulation

    with _quiet():
        sim = Simulation(blocks, connections, dt=W.DT, log=False)

    def run(n_ticks: int) -> np.ndarray:
        with _quiet():
            # the initial evaluation records t = 0; n_ticks-1 steps follow
            sim.run(duration=(n_ticks - 1) * W.DT, reset=True)
        _, data = scope.read()
        return _check_len(np.asarray(data)[0], n_ticks, who)
    return run


def prepare_w1_pathsim() -> Runner:
    from pathsim import Connection
    from pathsim.blocks import (Adder, DiscreteStateSpace, FIR, Scope,
                                SinusoidalSource)

    Ad, Bd, C, _ = W.plant_discrete()
    ref = SinusoidalSource(frequency=W.F_REF, amplitude=1.0, phase=0.0)
    # one-step-ahead output: the event sees x[k-1], u[k-1] and emits y[k]
    plant = DiscreteStateSpace(A=Ad, B=Bd, C=C @ Ad, D=C @ Bd, T=W.DT)
    ma = FIR(coeffs=np.full(W.MA_TAPS, 1.0 / W.MA_TAPS), T=W.DT)
    err = Adder("+-")
    pid = DiscreteStateSpace(*W.pid_ss(), T=W.DT)
    scope = Scope()
    blocks = [ref, plant, ma, err, pid, scope]       # event order: plant, ma, pid
    connections = [
        Connection(plant, ma, scope),
        Connection(ref, err[0]),
        Connection(ma, err[1]),
        Connection(err, pid),
        Connection(pid, plant),
    ]
    return _pathsim_runner(blocks, connections, scope, "PathSim W1")


def prepare_w2_pathsim(n_blocks: int, tap: int | None = None) -> Runner:
    from pathsim import Connection
    from pathsim.blocks import DiscreteStateSpace, Scope, SinusoidalSource

    tap = _tap(n_blocks, tap)
    A, B, C, D = W.lowpass_ss()
    src = SinusoidalSource(frequency=W.F_REF, amplitude=1.0, phase=0.0)
    lps = [DiscreteStateSpace(A=A, B=B, C=C, D=D, T=W.DT)
           for _ in range(n_blocks)]
    scope = Scope()
    chain = [src] + lps
    connections = []
    for i in range(n_blocks):
        targets = [lps[i]] + ([scope] if i - 1 == tap else [])
        connections.append(Connection(chain[i], *targets))
    if tap == n_blocks - 1:
        connections.append(Connection(lps[-1], scope))
    blocks = chain + [scope]            # event order: source to sink
    return _pathsim_runner(blocks, connections, scope, f"PathSim W2 N={n_blocks}")


def w1_pathsim(n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W1 plant position in PathSim, shape ``(n_ticks,)``."""
    return prepare_w1_pathsim()(n_ticks)


def w2_pathsim(n_blocks: int, n_ticks: int = W.N_TICKS,
               tap: int | None = None) -> np.ndarray:
    """W2 last-block (or block ``tap``) output in PathSim, shape ``(n_ticks,)``."""
    return prepare_w2_pathsim(n_blocks, tap)(n_ticks)


# =========================================================================== python-control
def _control_runner(sys, flatten: bool, who) -> Runner:
    import control as ct

    if flatten:
        sys = ct.StateSpace(sys.A, sys.B, sys.C, sys.D, W.DT)

    def run(n_ticks: int) -> np.ndarray:
        t = np.arange(n_ticks) * W.DT                # exactly on the dt grid
        r = W.reference(n_ticks)
        with _quiet():
            res = ct.input_output_response(sys, t, r)
        return _check_len(res.outputs, n_ticks, who)
    return run


def prepare_w1_control(flatten: bool = False) -> Runner:
    import control as ct

    dt = W.DT
    with _quiet():
        plant = ct.ss(*W.plant_discrete(), dt, inputs="u", outputs="y",
                      name="plant")
        ma = ct.ss(*W.moving_average_ss(), dt, inputs="y", outputs="ma",
                   name="ma")
        err = ct.summing_junction(inputs=["r", "-ma"], output="e", dt=dt,
                                  name="err")
        pid = ct.ss(*W.pid_ss(), dt, inputs="e", outputs="u", name="pid")
        sys = ct.interconnect([plant, ma, err, pid], inputs="r", outputs="y",
                              dt=dt, name="w1")
    return _control_runner(sys, flatten, "python-control W1")


def prepare_w2_control(n_blocks: int, flatten: bool = False,
                       tap: int | None = None) -> Runner:
    import control as ct

    tap = _tap(n_blocks, tap)
    dt = W.DT
    A, B, C, D = W.lowpass_ss()
    with _quiet():
        subs = [ct.ss(A, B, C, D, dt, inputs="s" if i == 0 else f"y{i - 1}",
                      outputs=f"y{i}", name=f"lp{i}")
                for i in range(n_blocks)]
        sys = ct.interconnect(subs, inputs="s", outputs=f"y{tap}",
                              dt=dt, name="w2", check_unused=False)
    return _control_runner(sys, flatten, f"python-control W2 N={n_blocks}")


def w1_control(n_ticks: int = W.N_TICKS, flatten: bool = False) -> np.ndarray:
    """W1 plant position via python-control ``input_output_response``."""
    return prepare_w1_control(flatten)(n_ticks)


def w2_control(n_blocks: int, n_ticks: int = W.N_TICKS,
               flatten: bool = False, tap: int | None = None) -> np.ndarray:
    """W2 last-block (or block ``tap``) output via python-control."""
    return prepare_w2_control(n_blocks, flatten, tap)(n_ticks)


# =========================================================================== registry
#: name -> (prepare_w1, prepare_w2); prepare_w2 takes n_blocks.
PEERS = {
    "bdsim": (prepare_w1_bdsim, prepare_w2_bdsim),
    "pathsim": (prepare_w1_pathsim, prepare_w2_pathsim),
    "python-control": (prepare_w1_control, prepare_w2_control),
}
