"""Test one block without a diagram: :func:`run_block` runs its kernels tick by tick.

::

    from palpate.blocks import FirstOrderLowPass
    from palpate.blocks.testing import run_block

    run = run_block(FirstOrderLowPass(0.05), {"u": np.ones((100, 1))}, dt=1e-3)
    run.outputs["y"]          # (100, 1): one row per tick
    run.states["y"]           # (100, 1): the state after each tick's update

A tick follows the compiled diagram exactly: at tick ``k`` a block that is due
(``k >= offset`` and ``(k - offset) % rate == 0``) writes its outputs, then
updates its state from the state before the tick; a block that is not due holds
its outputs (zero before its first tick) and its state. Widths, ``configure(dt)``
and ``pack_params`` are resolved as ``compile()`` resolves them: an inherited
input width (``None``) takes the width of the input given for it, inherited
output widths come from :meth:`Block.infer_output_widths`. The run works on a
copy of the block (:func:`palpate.blocks.base.working_copy`), so the block passed
in is never changed and can go into a diagram afterwards.

With ``jit=True`` the kernels run as the loop runs them: as the engine's fresh
copies (:func:`palpate.diagrams.cache.compiled_copy`), whose identity covers every
value they and their helpers read, so a constant edited in another module is
never served stale from numba's cache of the user's own dispatchers.

``jit=False`` calls the kernels' Python functions (``kernel.py_func``), so a
breakpoint or ``pdb`` inside a kernel stops there; functions the kernel calls
stay compiled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import checks
from .base import Block, kernels_of, working_copy

__all__ = ["BlockRun", "run_block"]


@dataclass
class BlockRun:
    """What :func:`run_block` recorded, one row per tick run.

    ticks: (n,) the ticks ``k`` (integers); ``t`` = ``ticks * dt`` in s.
    outputs: ``{port: (n, width)}``, the outputs after tick k's output phase (held between due ticks),
        what ``res["block.port"]`` of a compiled diagram logs at tick k.
    states: ``{name: (n, size)}``, the state after tick k's update: row k is what
        ``sim.get_state("block.name")`` returns after ``run(steps=k + 1)``.
    block: the working copy that ran (widths resolved, configured); params: the kernel's packed ``p``.
    stopped: True when the block's update asked to end the run (``can_stop``) at the last tick.
    """

    ticks: np.ndarray
    t: np.ndarray
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    states: dict[str, np.ndarray] = field(default_factory=dict)
    block: Block | None = None
    params: np.ndarray | None = None
    stopped: bool = False


def run_block(block: Block, inputs: dict | None = None, steps: int | None = None, dt: float = 1e-3,
              jit: bool = True) -> BlockRun:
    """Run ``block``'s kernels for ``steps`` ticks of ``dt`` seconds and record its outputs and states.

    Args:
        block: the block (not changed: the run works on a copy).
        inputs: ``{input port: values}`` for every input port; values are a 2-D array of shape
            (steps, width) (row k feeds tick k), or a constant: a scalar (filling the width, 1 when
            inherited) or a 1-D array of the port's width.
        steps: ticks to run; default the rows of the 2-D inputs (required when every input is constant).
        dt: the base period in s (the diagram's ``dt``).
        jit: False runs the kernels as plain Python (``py_func``), for pdb.

    Raises ValueError for a missing, unknown or mis-sized input, or a block whose widths cannot be resolved.
    """
    if not isinstance(block, Block):
        raise ValueError(f"run_block: block must be a palpate Block, got {block!r}")
    dt = checks.positive("run_block dt", dt)
    who = type(block).__name__
    twin = working_copy(block)
    given = dict(inputs or {})
    unknown = [n for n in given if n not in twin.inputs]
    if unknown:
        raise ValueError(f"{who} has no input {unknown[0]!r}; inputs: {list(twin.inputs)}")
    missing = [n for n in twin.inputs if n not in given]
    if missing:
        raise ValueError(f"{who}: give a value for input {missing[0]!r} (inputs: {list(twin.inputs)})")
    values = {n: checks.float_array(f"{who} input {n!r}", v, allow_inf=True) for n, v in given.items()}
    rows = {n: v.shape[0] for n, v in values.items() if v.ndim == 2}
    if steps is None:
        if not rows:
            raise ValueError(f"run_block({who}): give steps, or an input of shape (steps, width)")
        steps = min(rows.values())
    steps = checks.count("run_block steps", steps, minimum=0)
    short = [n for n, r in rows.items() if r < steps]
    if short:
        raise ValueError(f"{who} input {short[0]!r} has {rows[short[0]]} rows, fewer than steps={steps}")

    rate, offset = _rate(twin, dt)
    signals = _inputs(twin, values, steps, who)
    _resolve_output_widths(twin, who)
    twin._base_dt = dt
    twin._effective_rate = rate
    twin.configure(dt)
    p = np.ascontiguousarray(twin.pack_params(dict(twin.params), dt), dtype=np.float64)
    if p.ndim != 1:
        raise ValueError(f"{who}.pack_params must return a 1-D array, got shape {p.shape}")
    x = np.ascontiguousarray(np.concatenate([np.ravel(v) for v in twin.states.values()])
                             if twin.states else np.zeros(0), dtype=np.float64)
    widths = {n: port.width for n, port in twin.outputs.items()}
    y = np.zeros(sum(widths.values()))
    u = np.zeros(sum(s.shape[1] for s in signals))
    output, update = kernels_of(twin)
    if any(widths.values()) and output is None:
        raise ValueError(f"{who} has outputs but its class defines no output kernel")
    if jit:
        from palpate.diagrams.cache import Fingerprint, compiled_copy

        memo = Fingerprint()
        output, update = (compiled_copy(fn, "call", memo) for fn in (output, update))
    else:
        output, update = (getattr(fn, "py_func", fn) for fn in (output, update))

    y_log = np.zeros((steps, y.size))
    x_log = np.zeros((steps, x.size))
    stopped = False
    n = 0
    for k in range(steps):
        if k >= offset and (k - offset) % rate == 0:
            at = 0
            for s in signals:
                u[at:at + s.shape[1]] = s[k]
                at += s.shape[1]
            if output is not None:
                output(k, x, u, p, y)
            if update is not None:
                flag = update(k, x, u, p)
                stopped = bool(twin.can_stop and flag != 0)
        y_log[k] = y
        x_log[k] = x
        n = k + 1
        if stopped:
            break
    return BlockRun(
        ticks=np.arange(n), t=np.arange(n) * dt,
        outputs=_split(y_log[:n], widths),
        states=_split(x_log[:n], {name: np.asarray(v).size for name, v in twin.states.items()}),
        block=twin, params=p, stopped=stopped,
    )


def _rate(block: Block, dt: float) -> tuple[int, int]:
    if block.sample_time is None:
        return block.rate, block.offset
    ratio = block.sample_time / dt
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"{type(block).__name__}: period {block.sample_time:g} s is not an integer multiple "
                         f"of dt = {dt:g} s")
    return m, block.offset


def _inputs(block: Block, values: dict[str, np.ndarray], steps: int, who: str) -> list[np.ndarray]:
    """Each input as a (steps, width) array, in declaration order; inherited input widths resolved."""
    out = []
    for name, port in block.inputs.items():
        v = values[name]
        if v.ndim > 2:
            raise ValueError(f"{who} input {name!r} must be a constant or an array (steps, width), got shape {v.shape}")
        given = v.shape[-1] if v.ndim >= 1 else None
        width = port.width if port.width is not None else (given if given is not None else 1)
        if given is not None and given != width and not (v.ndim == 1 and given == 1):
            raise ValueError(f"{who} input {name!r} has width {width}, got values of width {given}")
        port.width = width
        if v.ndim == 2:
            out.append(np.ascontiguousarray(v[:steps]))
        else:
            out.append(np.broadcast_to(v.reshape(-1), (steps, width)) if steps else np.zeros((0, width)))
    return out


def _resolve_output_widths(block: Block, who: str) -> None:
    if any(p.width is None for p in block.outputs.values()):
        widths = block.infer_output_widths({n: p.width for n, p in block.inputs.items()})
        for name, width in widths.items():
            if block.outputs[name].width is None and width is not None:
                block.outputs[name].width = int(width)
    unknown = [n for n, p in block.outputs.items() if p.width is None]
    if unknown:
        raise ValueError(f"{who}: cannot infer the width of output {unknown[0]!r}; give it in the constructor")


def _split(log: np.ndarray, sizes: dict[str, int]) -> dict[str, np.ndarray]:
    out, at = {}, 0
    for name, size in sizes.items():
        out[name] = log[:, at:at + size].copy()
        at += size
    return out
