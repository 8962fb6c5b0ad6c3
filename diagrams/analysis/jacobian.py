"""Finite-difference Jacobians of one block's compiled kernels at one tick.

The block's tick is evaluated exactly as the loop evaluates it: ``output`` and
then ``update`` on the same copy of the state (an output kernel may write
scratch state that the update reads, e.g. ``Tissue``'s ``scratch_depth``), with
the inputs the block saw at that tick and its packed parameters. So one call of
``tick(x, u)`` returns ``(y, x+)`` and the Jacobians are

    A = d x+ / d x,   B = d x+ / d u,   C = d y / d x,   D = d y / d u.

Method: central differences, one variable at a time, with the step
``h_j = step * max(|v_j|, 1e-3)`` in the variable's own units (``step = 1e-6`` by
default: 1 nm for a position near 0 m, 1 nm/s for a velocity at rest, 75 nN for a
0.075 N force). A central difference is exact, up to rounding, for a kernel that
is linear in the variable, and has an error of order ``h^2`` times the third
derivative otherwise.

A state entry that the kernel uses as a counter, a phase or a flag (compared
with ``==``, truncated with ``int``) is not differentiable: its one-sided
differences disagree. Such an entry is reported as *discrete*: an analysis keeps
it at its operating value and leaves it out of the linear state. The test: the
second difference ``|f(v + h) - 2 f(v) + f(v - h)|`` exceeds a quarter of the
first ``|f(v + h) - f(v - h)|`` (plus a rounding allowance). An input that fails
the same test (a quantizer, a switch, a kink right at the operating point) keeps
its central difference, the average of both sides, and is reported too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..cache import compiled_copy
from ..compiler import FlatBlock, kernels_of

__all__ = ["FD_STEP", "FD_FLOOR", "BlockJacobian", "block_jacobian"]

FD_STEP = 1e-6
"""Relative finite-difference step."""

FD_FLOOR = 1e-3
"""The step is ``FD_STEP * max(|v|, FD_FLOOR)``: at least 1e-9 in the variable's units."""

_ROUNDING = 64 * np.finfo(float).eps


@dataclass
class BlockJacobian:
    """``(A, B, C, D)`` over all of the block's state entries and inputs at one tick.

    ``discrete_states`` and ``rough_inputs`` hold the indices that failed the
    smoothness test (see the module docstring).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    discrete_states: set[int] = field(default_factory=set)
    rough_inputs: set[int] = field(default_factory=set)


def block_tick(fb: FlatBlock, k: int, p: np.ndarray):
    """``tick(x, u) -> concatenate([y, x+])`` of the block at tick ``k``: output, then update, on copies.

    The kernels run as the compiled loop's copies of them (``cache.compiled_copy``), keyed by the
    identity of the code they run, so an edited constant they read is never served stale.
    """
    output, update = (compiled_copy(fn, "call") for fn in kernels_of(fb.block))
    ny = fb.y.stop - fb.y.start
    k = int(k)

    def tick(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        xx = np.ascontiguousarray(x, dtype=np.float64).copy()
        uu = np.ascontiguousarray(u, dtype=np.float64)
        y = np.zeros(ny)
        if output is not None:
            output(k, xx, uu, p, y)
        if update is not None:
            update(k, xx, uu, p)
        return np.concatenate([y, xx])

    return tick


def block_jacobian(fb: FlatBlock, k: int, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                   step: float = FD_STEP) -> BlockJacobian:
    """Central-difference Jacobians of block ``fb`` at tick ``k``, state ``x``, inputs ``u``, parameters ``p``."""
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"fd_step must be a positive relative step, got {step!r}")
    tick = block_tick(fb, k, np.ascontiguousarray(p, dtype=np.float64))
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    nx, nu = x.size, u.size
    ny = fb.y.stop - fb.y.start
    f0 = tick(x, u)
    J = np.zeros((f0.size, nx + nu))
    rough: list[int] = []
    v0 = np.concatenate([x, u])
    for j in range(nx + nu):
        h = step * max(abs(v0[j]), FD_FLOOR)
        vp, vm = v0.copy(), v0.copy()
        vp[j] += h
        vm[j] -= h
        fp = tick(vp[:nx], vp[nx:])
        fm = tick(vm[:nx], vm[nx:])
        first = fp - fm
        second = fp - 2.0 * f0 + fm
        allowance = _ROUNDING * (np.abs(f0).max(initial=0.0) + 1.0)
        if np.abs(second).max(initial=0.0) > 0.25 * np.abs(first).max(initial=0.0) + allowance:
            rough.append(j)
        J[:, j] = first / (2.0 * h)
    return BlockJacobian(
        A=J[ny:, :nx], B=J[ny:, nx:], C=J[:ny, :nx], D=J[:ny, nx:],
        discrete_states={j for j in rough if j < nx}, rough_inputs={j - nx for j in rough if j >= nx},
    )
