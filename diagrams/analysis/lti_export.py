"""Export of LTI blocks to python-control.

Every block whose ``lti()`` gives ``(A, B, C, D, dt)`` (gains, sums, routing,
unit delays, low-pass and moving-average filters, discrete and discretized
state spaces and transfer functions, PID and integrators without limits, the
impedance model, the robot without Coulomb friction or force limit) exports to
a ``control.StateSpace`` (or ``control.TransferFunction``) with

* ``dt`` the block's own period in seconds (its rate times the diagram's base
  period); a static block (no state, ``lti()`` dt None) gets its period too;
* the system named after the block (nested names with ``_`` for ``.``, which
  python-control does not allow in names);
* input and output signals ``port[i]`` for every entry of every port, in
  declaration order, so that python-control addresses them as
  ``"block.port[i]"`` (``control.interconnect(..., connections=[["plant.u",
  "pid.y"]])`` wires exported blocks like the diagram does);
* states named after the block's declared states (``"i[0]"``, ``"p[2]"``) when
  the LTI state is the block's state (or its leading part, as for state-space
  blocks whose scratch follows the state); ``"x[i]"`` otherwise (e.g. the delay
  line of a :class:`~palpate.blocks.filters.MovingAverage`, whose kernel keeps a ring).
"""

from __future__ import annotations

import difflib

import control
import numpy as np

from ..compiler import Layout, build_layout
from ..diagram import Diagram
from ..errors import DiagramError

__all__ = [
    "block_system", "export", "lti_blocks", "lti_state_names", "port_names", "state_entry_names", "system_name",
    "transfer_function",
]


def system_name(block_name: str) -> str:
    """A python-control system name for a flat block name (``"chain.ma_slow"`` -> ``"chain_ma_slow"``)."""
    return block_name.replace(".", "_")


def port_names(ports: dict) -> list[str]:
    """``"port[i]"`` for every entry of a block's ports (``block.inputs`` or ``block.outputs``), in order."""
    return [f"{name}[{i}]" for name, port in ports.items() for i in range(port.width)]


def state_entry_names(states: dict) -> list[str]:
    """``"state[i]"`` for every entry of a block's declared states, in order."""
    return [f"{name}[{i}]" for name, value in states.items() for i in range(int(np.size(value)))]


def lti_state_names(block, n: int) -> list[str]:
    """Names of the ``n`` states of ``block.lti()`` (see the module docstring)."""
    entries = [(name, int(np.size(value))) for name, value in block.states.items()]
    if n == sum(size for _, size in entries):
        return state_entry_names(block.states)
    if entries and n == entries[0][1]:
        return [f"{entries[0][0]}[{i}]" for i in range(n)]
    return [f"x[{i}]" for i in range(n)]


def block_period(block):
    """The block's period in seconds once compiled, else None."""
    try:
        return block.period()
    except ValueError:
        return None


def block_system(block, name: str, form: str = "ss"):
    """The compiled ``block`` (named ``name`` in its diagram) as a python-control system.

    form: ``"ss"`` for a ``control.StateSpace``, ``"tf"`` for a ``control.TransferFunction``.
    Raises DiagramError if the block is not LTI (its ``lti()`` is None).
    """
    if form not in ("ss", "tf"):
        raise ValueError(f"form must be 'ss' or 'tf', got {form!r}")
    lti = block.lti()
    if lti is None:
        raise DiagramError(
            f"block {name!r} ({type(block).__name__}) is not LTI as configured (its lti() is None); "
            "linearize the diagram around an operating point instead"
        )
    A, B, C, D, dt = lti
    if dt is None or dt is True:
        period = block_period(block)
        dt = period if period is not None else dt
    n = A.shape[0]
    sys = control.ss(
        A, B, C, D, dt,
        inputs=port_names(block.inputs), outputs=port_names(block.outputs),
        states=lti_state_names(block, n), name=system_name(name),
    )
    if form == "tf":
        return transfer_function(sys)
    return sys


def transfer_function(sys: control.StateSpace) -> control.TransferFunction:
    """``sys`` as a ``control.TransferFunction`` with the same names, through its Markov parameters.

    The common denominator is the characteristic polynomial ``det(z I - A) = sum a_i z^(n-i)``
    (from the eigenvalues, exact for the triangular ``A`` of delay lines), and the numerator of
    each entry is ``b_j = sum_{i <= j} a_i h_(j-i)`` with ``h_0 = D`` and ``h_k = C A^(k-1) B``:
    exact polynomial algebra, without the ill-conditioned eigenvalues of ``A - B C`` that a
    generic conversion needs (a 40-tap moving average loses 1e-8 that way).
    """
    A, B, C, D = (np.asarray(m, dtype=np.float64) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    a = np.real(np.poly(np.linalg.eigvals(A))) if n else np.ones(1)
    markov = [D]
    M = B
    for _ in range(n):
        markov.append(C @ M)
        M = A @ M
    b = np.array([sum(a[i] * markov[j - i] for i in range(j + 1)) for j in range(n + 1)])  # (n + 1, q, m)
    num = [[list(b[:, i, j]) for j in range(B.shape[1])] for i in range(C.shape[0])]
    den = [[list(a) for _ in range(B.shape[1])] for _ in range(C.shape[0])]
    return control.tf(num, den, sys.dt, inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                      name=sys.name)


def layout_of(target) -> Layout:
    """The layout of a Simulator, or of a Diagram (laid out, not compiled)."""
    from ..runtime import Simulator

    if isinstance(target, Simulator):
        return target.layout
    if isinstance(target, Diagram):
        return build_layout(target)
    raise DiagramError(f"expected a Diagram or a Simulator, got {type(target).__name__}")


def export(target, block: str, form: str = "ss"):
    """Block ``block`` (its flat name, e.g. ``"chain.ma_slow"``) of a Diagram or Simulator, as python-control."""
    layout = layout_of(target)
    fb = layout.by_name.get(block)
    if fb is None:
        close = difflib.get_close_matches(block, list(layout.by_name), n=5)
        hint = f"; did you mean {close}?" if close else f"; blocks: {list(layout.by_name)}"
        raise DiagramError(f"unknown block {block!r}{hint}")
    return block_system(fb.block, fb.name, form)


def lti_blocks(target, form: str = "ss") -> dict:
    """Every LTI block of a Diagram or Simulator, by flat name, as python-control systems."""
    layout = layout_of(target)
    return {fb.name: block_system(fb.block, fb.name, form) for fb in layout.blocks
            if fb.name not in layout.exported_inputs and fb.block.lti() is not None}
