"""Linearization of a diagram between ports, as a named discrete ``control.StateSpace``.

``linearize(target, inputs, outputs, operating_point=None, loop_break=None)``
returns the linear model of the blocks on the paths from ``inputs`` to
``outputs`` (ports named as in :mod:`palpate.diagrams.analysis.ports`), with the
diagram's loops closed, or, with ``loop_break`` alone, the loop transfer at
the cut.

How it is assembled. Every block on the paths gets a linear model of one of its
ticks: ``block.lti()`` when the block has one (*exact*), else the central
finite differences of its compiled output and update kernels at the operating
point (:mod:`palpate.diagrams.analysis.jacobian`: output then update on the same state
copy, as the loop runs them; step ``1e-6 * max(|v|, 1e-3)``). These are wired as
the loop runs them, one base tick at a time: each block due at the tick
computes its outputs in the layout's order from the signals of this tick
(held values of blocks not due), then every due block updates from the
signals of the whole tick. A tick is thus an exact linear map of the state of
the path's blocks (plus the held outputs of blocks that do not run every
tick); the model is that map, or the product of the maps over ``period``.

The result is exact (equal to interconnecting the blocks' python-control
systems) when every block on the paths has ``lti()``; otherwise it is the
Jacobian of the compiled loop at the operating point. Blocks off the paths keep
their operating values and do not appear.

Rates. A path whose blocks all run at one rate gives a model at that rate. A
path through blocks of several rates (or through a ``Decimate``, which is
periodic in its factor) gives the *lifted* model: the product of the tick maps
over one period, so its state is the state at the start of a period, its inputs
are held over the period and its outputs are sampled at the period's first
tick. Without ``period`` that period is the slowest rate on the path, which
must be a multiple of every rate on it (else the error names the blocks of each
rate and asks for ``period=``); ``period=`` (s, a multiple of every rate on the
path) chooses it explicitly, also for a single-rate path (a 1 ms period over a
0.2 ms path is the model's five-step map). ``info.ticks`` says how many base
ticks a step spans.

The lifted model is exact for ports of blocks that run at the period (a 1 kHz
controller's input in a loop whose plant runs at 5 kHz): it *is* the sampled-data
loop the controller sees, with the hold of its output over the period and the
sampling of its measurements at the period's ticks. A model built at the fast
rate with the controller's transfer function (as if it ran every base tick)
leaves that hold out; the hold delays by about half a period, so such a model
shows about ``180 * f * T`` degrees more phase at ``f`` Hz for a period of ``T`` s
(0.36 deg at 1 Hz for T = 1 ms), plus whatever the controller's discretization at
the other rate changes (README, "A cascade, one loop at a time": 0.6 and 2.2 deg of
phase margin, 1.2 and 14 dB of gain margin for its motor cascade). The phase margin
differs by that phase at the gain crossover; the gain margin by the magnitude change
where the phase crossover moves, which can be large when it moves towards the slow
rate's Nyquist frequency.
For a break at a port of a fast block, the lifted loop sees only the period's
first tick (inputs held, outputs sampled): it is the loop of a controller that
would act once a period, not the fast loop; break at the slow side.

Operating point. ``None``: a Simulator's current state (the model is of its
next tick, ``sim.k``; the simulator is left as it was), a Diagram's initial
state at tick 0 (compiled only if a block needs finite differences). A dict
overrides states (``{"robot.p": [0, 0, -1e-4]}``) or external inputs
(``{"ref": 0.075}``) for the linearization only. An exact model does not depend
on the operating point.

Names. python-control forbids ``.`` in signal names, so the inputs and outputs
are ``signal_label(port, i)``: ``"pid.u"`` -> ``"pid_u[0]"``. States keep dots:
``"robot.p[2]"`` (a block's declared state when its LTI state is that state),
``"ma.x[5]"`` (an LTI state of another form), ``"tissue.relaxed_depth[0]"`` (a
finite-difference state), ``"pid.y[0]:held"`` (the held output of a block that
does not run every tick). With ``prune=True`` (default) states that no input
reaches or that reach no output (structurally: through nonzero entries) are
dropped; the transfer between the ports is unchanged.

Sign of a loop transfer. ``loop_break="pid.u"`` cuts the connection into
``pid.u``: the model's input is what ``pid.u`` reads and its output is the
negative of the driver's signal, ``L = -driver / input``, so that
``control.feedback(L, 1)`` is the loop again and ``control.stability_margins(L)``
(negative feedback) gives the loop's margins.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import control
import numpy as np

from ..compiler import FlatBlock, Layout, build_layout
from ..diagram import Diagram
from ..errors import DiagramError
from .lti_export import lti_state_names, port_names, state_entry_names
from .jacobian import FD_STEP, block_jacobian
from .ports import Point, path_blocks, rate_groups, resolve, signal_label

__all__ = ["linearize", "LinearizationInfo"]


@dataclass
class LinearizationInfo:
    """How a linearization was made.

    method: ``"exact"`` (every block from ``lti()``) or ``"finite differences"``.
    dt: the model's period, s; ticks: base ticks per model step (1 unless lifted).
    k0: the tick the model starts at (the operating point's).
    blocks: the blocks on the paths, in the loop's order.
    finite_difference_blocks: those linearized by finite differences.
    discrete_states: ``"block.state[i]"`` entries kept at their operating values
        (counters, phases, flags: not differentiable).
    rough_inputs: ``"block.port[i]"`` inputs whose kernel is not smooth at the operating point.
    signals: python-control signal name -> the palpate point and entry it stands for.
    """

    method: str
    dt: float
    ticks: int
    k0: int
    blocks: list[str]
    finite_difference_blocks: list[str]
    discrete_states: list[str] = field(default_factory=list)
    rough_inputs: list[str] = field(default_factory=list)
    signals: dict[str, str] = field(default_factory=dict)


def _as_list(value, role: str) -> list:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    try:
        return list(value)
    except TypeError:
        raise DiagramError(f"{role} must be a port name or a list of port names, got {value!r}") from None


def _due(fb: FlatBlock, k: int) -> bool:
    if fb.rate == 1:
        return True
    d = k - fb.offset
    return d >= 0 and d % fb.rate == 0


def _frame(layout: Layout, names: list[str], period) -> int:
    """Base ticks per model step, after the rate checks."""
    groups = rate_groups(layout, names)
    dt = layout.dt

    def listing() -> str:
        parts = []
        for (ticks, offset), blocks in sorted(groups.items()):
            at = f"{ticks * dt * 1e3:g} ms" + (f" (offset {offset})" if offset else "")
            parts.append(f"{at}: {', '.join(blocks)}")
        return "; ".join(parts)

    if period is None:
        if len(groups) <= 1:
            return next(iter(groups))[0] if groups else 1
        ticks = math.lcm(*(t for t, _ in groups))
        slowest = max(t for t, _ in groups)
        if ticks != slowest:
            raise DiagramError(
                f"the path runs at several rates ({listing()}) and the slowest ({slowest * dt:g} s) is not a "
                f"multiple of the others; pass period= (s), a multiple of every one, e.g. period={ticks * dt:g}"
            )
        return ticks
    if not (np.isfinite(period) and period > 0):
        raise DiagramError(f"period must be a positive number of seconds, got {period!r}")
    ticks = int(round(period / dt))
    if ticks < 1 or abs(ticks * dt - period) > 1e-9 * max(period, dt):
        raise DiagramError(f"period {period:g} s is not a whole number of base ticks of {dt:g} s")
    bad = [f"{', '.join(b)} (every {t * dt * 1e3:g} ms)" for (t, _), b in groups.items() if ticks % t]
    if bad:
        raise DiagramError(f"period {period:g} s is not a multiple of the period of {'; '.join(bad)}")
    return ticks


# -- operating point -------------------------------------------------------------------------


class _OperatingPoint:
    """Apply overrides to a simulator, record the trajectory of one model step, restore everything."""

    def __init__(self, layout: Layout, overrides):
        if not isinstance(overrides, (dict, type(None))):
            raise DiagramError(f"operating_point must be None or a dict, got {type(overrides).__name__}")
        self.overrides = dict(overrides or {})
        self.slices = {}
        for key in self.overrides:
            if key in layout.exported_inputs:
                continue
            sl = self._state_slice(layout, key)
            if sl is None:
                raise DiagramError(
                    f"operating_point key {key!r} is neither an external input ({list(layout.exported_inputs)}) "
                    "nor a block state 'block.state'"
                )
            self.slices[key] = sl

    @staticmethod
    def _state_slice(layout: Layout, key: str):
        block, dot, state = key.rpartition(".")
        fb = layout.by_name.get(block) if dot else None
        if fb is None or state not in fb.block.states:
            return None
        start = fb.x.start
        for name, value in fb.block.states.items():
            size = int(np.size(value))
            if name == state:
                return slice(start, start + size)
            start += size
        return None

    def record(self, sim, ticks: int):
        """(X before, S after) of each tick of one model step from the simulator's tick."""
        saved = (sim.X.copy(), sim.S.copy(), sim.U.copy(), sim.k, sim.stopped_by)
        saved_inputs = {}
        try:
            for key, value in self.overrides.items():
                if key in self.slices:
                    sl = self.slices[key]
                    sim.X[sl] = np.broadcast_to(np.asarray(value, dtype=np.float64).ravel(), (sl.stop - sl.start,))
                else:
                    saved_inputs[key] = sim.get_param(f"{key}.value")
                    sim.set_input(key, value)
            trajectory = []
            for _ in range(ticks):
                x_before = sim.X.copy()
                sim.step()
                trajectory.append((x_before, sim.S.copy()))
            return saved[3], trajectory
        finally:
            sim.X[:] = saved[0]
            sim.S[:] = saved[1]
            sim.U[:] = saved[2]
            sim.k = saved[3]
            sim.stopped_by = saved[4]
            for key, value in saved_inputs.items():
                sim.set_input(key, value)


def _gather(layout: Layout, fb: FlatBlock, S: np.ndarray) -> np.ndarray:
    parts = [S[layout.signals["{}.{}".format(*layout.drivers[(fb.name, port)])]] for port in fb.block.inputs]
    return np.concatenate(parts) if parts else np.zeros(0)


# -- the linear tick ---------------------------------------------------------------------------


class _Slot:
    """One block of the path: its linear model and where its state lives in the model's state."""

    def __init__(self, fb: FlatBlock, lti):
        self.fb = fb
        self.name = fb.name
        self.lti = lti
        self.jacobians: dict[int, object] = {}
        self.kept: np.ndarray | None = None
        self.x0 = 0
        self.nx = 0
        self.h0 = 0
        self.held = False
        self.ny = fb.y.stop - fb.y.start
        offsets, at = {}, 0
        for name, port in fb.block.inputs.items():
            offsets[name] = (at, port.width)
            at += port.width
        self.in_offsets = offsets
        self.nu = at
        offsets, at = {}, 0
        for name, port in fb.block.outputs.items():
            offsets[name] = (at, port.width)
            at += port.width
        self.out_offsets = offsets

    def matrices(self, t: int):
        if self.lti is not None:
            return self.lti[:4]
        jac = self.jacobians[t]
        kept = self.kept
        return jac.A[np.ix_(kept, kept)], jac.B[kept, :], jac.C[:, kept], jac.D

    def state_names(self) -> list[str]:
        if self.lti is not None:
            local = lti_state_names(self.fb.block, self.nx)
        else:
            local = state_entry_names(self.fb.block.states)
            local = [local[i] for i in self.kept]
        names = [f"{self.name}.{s}" for s in local]
        if self.held:
            names += [f"{self.name}.{s}:held" for s in port_names(self.fb.block.outputs)]
        return names


def _block_lti(fb: FlatBlock):
    """``(A, B, C, D, dt)`` of ``fb.block.lti()`` as float arrays, or None."""
    try:
        lti = fb.block.lti()
    except ValueError as exc:
        raise DiagramError(f"block {fb.name!r} ({type(fb.block).__name__}): {exc}") from exc
    if lti is None:
        return None
    return tuple(np.asarray(m, dtype=np.float64) for m in lti[:4]) + (lti[4],)


class _Assembly:
    """The linear tick maps of the path and their product over one model step."""

    def __init__(self, layout: Layout, slots: list[_Slot], inputs: list[Point], breaks: list[Point],
                 loop_mode: bool):
        self.layout = layout
        self.slots = slots
        self.by_name = {s.name: s for s in slots}
        nz = 0
        for s in slots:
            s.x0 = nz
            nz += s.nx
            if s.held:
                s.h0 = nz
                nz += s.ny
        self.nz = nz
        self.breaks = breaks
        self.loop_mode = loop_mode
        self.w_at: dict[tuple[str, tuple[str, str]], tuple[int, int]] = {}
        nw = 0
        for p in breaks if loop_mode else inputs:
            kind = "cut" if loop_mode else p.side
            for ref in p.refs:
                self.w_at[(kind, ref)] = (nw, p.width)
            nw += p.width
        self.nw = nw
        self.nv = nz + nw
        self.cut_in = {t for b in breaks if b.side == "in" for t in b.refs}
        self.cut_out = {b.ref for b in breaks if b.side == "out"}

    # expressions are (rows, nz + nw) matrices over [state; input]

    def _w(self, key, width) -> np.ndarray:
        e = np.zeros((width, self.nv))
        if key in self.w_at:
            at, w = self.w_at[key]
            e[:, self.nz + at:self.nz + at + w] = np.eye(w)
        return e

    def _cut(self, ref, width) -> np.ndarray:
        return self._w(("cut", ref), width)

    def signal(self, sig, ref, width) -> np.ndarray | None:
        """The value of output port ``ref`` as its readers see it."""
        if ref in self.cut_out:
            return self._cut(ref, width)
        base = self.source(sig, ref, width)
        if base is None:
            return None
        return base + self._w(("out", ref), width)

    def source(self, sig, ref, width) -> np.ndarray | None:
        """The block's own value of output port ``ref`` (no perturbation, no cut)."""
        if ref[0] not in self.by_name:
            return np.zeros((width, self.nv))
        return sig.get(ref)

    def port(self, sig, ref, width) -> np.ndarray | None:
        """What input port ``ref`` reads."""
        if ref in self.cut_in:
            return self._cut(ref, width)
        src = self.layout.drivers[ref]
        value = self.signal(sig, src, width)
        if value is None:
            return None
        return value + self._w(("in", ref), width)

    def _inputs(self, sig, slot: _Slot) -> tuple[np.ndarray, list[int]]:
        """The block's input vector; ``stale`` lists entries whose driver has not run yet this tick."""
        rows, stale = [], []
        for name, (at, width) in slot.in_offsets.items():
            value = self.port(sig, (slot.name, name), width)
            if value is None:
                stale += list(range(at, at + width))
                value = np.zeros((width, self.nv))
            rows.append(value)
        u = np.vstack(rows) if rows else np.zeros((0, self.nv))
        return u, stale

    def _place(self, M: np.ndarray, col: int) -> np.ndarray:
        e = np.zeros((M.shape[0], self.nv))
        e[:, col:col + M.shape[1]] = M
        return e

    def tick(self, t: int, k: int):
        """``(next-state rows, signals)`` of tick ``t`` of the step (global tick ``k``)."""
        sig: dict[tuple[str, str], np.ndarray] = {}
        due = {s.name: _due(s.fb, k) for s in self.slots}
        for s in self.slots:
            if not due[s.name]:
                for name, (at, width) in s.out_offsets.items():
                    sig[(s.name, name)] = self._place(np.eye(width), s.h0 + at)
        outputs = {}
        for s in self.slots:
            if not due[s.name]:
                continue
            A, B, C, D = s.matrices(t)
            u, stale = self._inputs(sig, s)
            if stale and np.any(D[:, stale] != 0.0):
                raise DiagramError(
                    f"block {s.name!r} ({type(s.fb.block).__name__}) reads inputs in its output kernel that it "
                    "does not declare as feedthrough; declare_direct_feedthrough() must list them"
                )
            y = self._place(C, s.x0) + D @ u
            outputs[s.name] = y
            for name, (at, width) in s.out_offsets.items():
                sig[(s.name, name)] = y[at:at + width]
        rows = np.zeros((self.nz, self.nv))
        for s in self.slots:
            if not due[s.name]:
                rows[s.x0:s.x0 + s.nx, s.x0:s.x0 + s.nx] = np.eye(s.nx)
                if s.held:
                    rows[s.h0:s.h0 + s.ny, s.h0:s.h0 + s.ny] = np.eye(s.ny)
                continue
            A, B, C, D = s.matrices(t)
            u, _ = self._inputs(sig, s)
            rows[s.x0:s.x0 + s.nx] = self._place(A, s.x0) + B @ u
            if s.held:
                rows[s.h0:s.h0 + s.ny] = outputs[s.name]
        return rows, sig

    def measure(self, sig, p: Point) -> np.ndarray:
        if p.side == "out":
            value = self.signal(sig, p.ref, p.width)
        else:
            value = self.port(sig, p.ref, p.width)
        return value

    def measure_cut(self, sig, b: Point) -> np.ndarray:
        """The driver's side of a cut, with the sign of a negative-feedback loop transfer."""
        if b.side == "in":
            src = self.layout.drivers[b.ref]
            base = self.source(sig, src, b.width) + self._w(("out", src), b.width)
        else:
            base = self.source(sig, b.ref, b.width)
        return -base

    def step(self, ticks: int, k0: int, outputs: list[Point]):
        """``(Phi, Gamma, H, J)``: the product of the tick maps over one step, outputs at its first tick."""
        Phi = np.eye(self.nz)
        Gam = np.zeros((self.nz, self.nw))
        for t in range(ticks):
            rows, sig = self.tick(t, k0 + t)
            if t == 0:
                meas = [self.measure_cut(sig, b) for b in self.breaks] if self.loop_mode else \
                    [self.measure(sig, p) for p in outputs]
                Y = np.vstack(meas)
            M, G = rows[:, :self.nz], rows[:, self.nz:]
            Phi = M @ Phi
            Gam = M @ Gam + G
        return Phi, Gam, Y[:, :self.nz], Y[:, self.nz:]


def _prune(A, B, C) -> np.ndarray:
    """States reached from the inputs and reaching the outputs, through nonzero entries."""
    n = A.shape[0]
    nz = A != 0.0

    def closure(seeds: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
        mark = seeds.copy()
        frontier = list(np.flatnonzero(mark))
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(adjacency[:, i] & ~mark):
                mark[j] = True
                frontier.append(j)
        return mark

    reached = closure(np.any(B != 0.0, axis=1) if B.size else np.zeros(n, bool), nz)
    observed = closure(np.any(C != 0.0, axis=0) if C.size else np.zeros(n, bool), nz.T)
    return np.flatnonzero(reached & observed)


def _finite_differences(sim, slots: list[_Slot], point: _OperatingPoint, ticks: int, fd_step: float):
    """Jacobians of the non-LTI slots at every tick of one step; returns (k0, discrete states, rough inputs)."""
    layout = sim.layout
    k0, trajectory = point.record(sim, ticks)
    discrete, rough = [], []
    for s in slots:
        if s.lti is not None:
            continue
        p = np.ascontiguousarray(sim.P[s.fb.p])
        inputs = port_names(s.fb.block.inputs)
        bad: set[int] = set()
        for t, (X, S) in enumerate(trajectory):
            if _due(s.fb, k0 + t):
                jac = block_jacobian(s.fb, k0 + t, X[s.fb.x], _gather(layout, s.fb, S), p, fd_step)
                s.jacobians[t] = jac
                bad |= jac.discrete_states
                rough += [name for name in (f"{s.name}.{inputs[i]}" for i in sorted(jac.rough_inputs))
                          if name not in rough]
        s.kept = np.array([i for i in range(s.fb.x.stop - s.fb.x.start) if i not in bad], dtype=np.int64)
        states = state_entry_names(s.fb.block.states)
        discrete += [f"{s.name}.{states[i]}" for i in sorted(bad)]
    return k0, discrete, rough


def _target(target, need_sim: bool):
    from ..runtime import Simulator

    if isinstance(target, Simulator):
        return target, target.layout
    if isinstance(target, Diagram):
        if need_sim:
            sim = target.compile(log=[], progress=False)
            return sim, sim.layout
        return None, build_layout(target)
    raise DiagramError(f"linearize needs a Diagram or a Simulator, got {type(target).__name__}")


def linearize(target, inputs=None, outputs=None, operating_point=None, loop_break=None, *, period=None,
              fd_step: float = FD_STEP, prune: bool = True, return_info: bool = False, name: str | None = None):
    """The discrete linear model of ``target`` (Diagram or Simulator) between ports (module docstring).

    inputs, outputs: port names (a name or a list); both, or neither with ``loop_break``.
    operating_point: None or a dict of state / external-input overrides.
    loop_break: a port name or a list of them, cut open; alone, the loop transfer at the cut(s).
        An input port, an output port (cut where the signal leaves) or an exported input or
        output of a nested diagram at any depth; the loops not cut stay closed.
    period: seconds; the lifted model's period (default: the path's slowest rate, module docstring).
    fd_step: relative finite-difference step (see :mod:`palpate.diagrams.analysis.jacobian`).
    prune: drop states structurally unreachable from the inputs or unobservable at the outputs.
    return_info: also return a :class:`LinearizationInfo`.
    name: the python-control system's name (no ``.``; default ``"L at pid_u"`` for a loop
        transfer, ``"err_u1 to plant_y"`` between ports).

    Returns a ``control.StateSpace`` with ``dt`` the model's period in s (and the info).
    """
    in_names = _as_list(inputs, "inputs")
    out_names = _as_list(outputs, "outputs")
    break_names = _as_list(loop_break, "loop_break")
    loop_mode = not in_names and not out_names
    if loop_mode and not break_names:
        raise DiagramError("linearize needs inputs and outputs (port names), or a loop_break alone")
    if not loop_mode and (not in_names or not out_names):
        missing = "inputs" if not in_names else "outputs"
        raise DiagramError(f"linearize got no {missing}; give both inputs and outputs, or a loop_break alone")

    sim, layout = _target(target, need_sim=False)
    ins = [resolve(layout, n, "input") for n in in_names]
    outs = [resolve(layout, n, "output") for n in out_names]
    cuts = [resolve(layout, n, "loop_break") for n in break_names]
    for role, points in (("inputs", ins), ("outputs", outs), ("loop_break", cuts)):
        seen = set()
        for p in points:
            if (p.side, p.ref) in seen:
                raise DiagramError(f"{role} names the port {p.name!r} twice")
            seen.add((p.side, p.ref))
    names = path_blocks(layout, ins, outs, cuts)
    ticks = _frame(layout, names, period)

    ltis = {name: _block_lti(layout.by_name[name]) for name in names}
    fd_names = [n for n in names if ltis[n] is None]
    if fd_names and sim is None:
        sim, layout = _target(target, need_sim=True)
        ins = [resolve(layout, p.name, "input") for p in ins]
        outs = [resolve(layout, p.name, "output") for p in outs]
        cuts = [resolve(layout, p.name, "loop_break") for p in cuts]
        ltis = {name: _block_lti(layout.by_name[name]) for name in names}

    point = _OperatingPoint(layout, operating_point)
    slots = [_Slot(layout.by_name[n], ltis[n]) for n in names]
    k0, discrete, rough = sim.k if sim is not None else 0, [], []
    if fd_names:
        k0, discrete, rough = _finite_differences(sim, slots, point, ticks, fd_step)
    for s in slots:
        s.nx = s.lti[0].shape[0] if s.lti is not None else s.kept.size
        s.held = not all(_due(s.fb, k0 + t) for t in range(ticks))
    Phi, Gam, H, J = _Assembly(layout, slots, ins, cuts, loop_mode).step(ticks, k0, outs)

    state_names = [n for s in slots for n in s.state_names()]
    if prune:
        keep = _prune(Phi, Gam, H)
        Phi, Gam, H = Phi[np.ix_(keep, keep)], Gam[keep], H[:, keep]
        state_names = [state_names[i] for i in keep]

    in_points = cuts if loop_mode else ins
    out_points = [_driver_point(layout, b) for b in cuts] if loop_mode else outs
    in_labels = [signal_label(p.name, i) for p in in_points for i in range(p.width)]
    out_labels = [signal_label(p.name, i) for p in out_points for i in range(p.width)]
    for role, labels in (("input", in_labels), ("output", out_labels)):
        if len(set(labels)) != len(labels):
            raise DiagramError(f"two {role} ports map to the same python-control name: {labels}")
    dt = ticks * layout.dt
    if name is None:
        plain = [p.name.replace(".", "_") for p in in_points], [p.name.replace(".", "_") for p in out_points]
        name = f"L at {', '.join(plain[0])}" if loop_mode else f"{', '.join(plain[0])} to {', '.join(plain[1])}"
    sys = control.ss(Phi, Gam, H, J, dt, inputs=in_labels, outputs=out_labels, states=state_names, name=name)
    if rough:
        warnings.warn(
            f"linearize: the kernels are not smooth at the operating point in {rough}; their central "
            "differences average both sides (a quantizer, a switch or a kink)", stacklevel=2)
    if not return_info:
        return sys
    signals = {signal_label(p.name, i): f"{p.name}[{i}]" for p in in_points + out_points for i in range(p.width)}
    info = LinearizationInfo(
        method="exact" if not fd_names else "finite differences", dt=dt, ticks=ticks, k0=k0, blocks=names,
        finite_difference_blocks=fd_names, discrete_states=discrete, rough_inputs=rough, signals=signals,
    )
    return sys, info


def _driver_point(layout: Layout, b: Point) -> Point:
    if b.side == "out":
        return b
    src = layout.drivers[b.ref]
    return Point("out", src[0], src[1], f"{src[0]}.{src[1]}", b.width)
