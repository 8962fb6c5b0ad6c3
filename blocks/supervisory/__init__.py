"""Supervisory state machines: a table-driven :class:`StateMachine` block and its builder :class:`Machine`.

Design: **table-driven; no user numba code.** A machine is described in Python
with a small affine expression language (:class:`Expr`); the block compiles the
description into float tables that one shared numba kernel interprets.
The expression language is in :mod:`~palpate.blocks.supervisory.expressions`, the builder in
:mod:`~palpate.blocks.supervisory.machine`, the block and its tables in
:mod:`~palpate.blocks.supervisory.table` and the kernel in :mod:`~palpate.blocks.supervisory.kernel`. Every
state machine in every diagram is therefore the same block *kind* (one compile
for all of them: the palpation sequencer, a cleft follower, a safety monitor),
and every number in the tables -- thresholds, durations, gains, offsets -- is
computed from named parameters that ``sim.set_param("sm.<name>", value)``
changes between runs without recompiling.

The signal vector
-----------------
At a due tick ``k`` (time ``k dt``; the block runs every ``T = Block.period()``)
the machine sees the vector ::

    z = [ u (all inputs, declaration order) | r (all registers) | 1 | t | clock |
          sin(w_1 t), cos(w_1 t), ..., sin(w_m t), cos(w_m t) ]

with ``t`` the **time in the current mode** in s (0 at the first tick of the
mode), ``clock = k dt`` the absolute time in s, and ``w_j = 2 pi f_j`` for the
declared ``frequencies`` f_j (Hz, a changeable parameter). Registers are the
machine's memory: float values written only by transition actions (latches).

Everything the machine computes is **affine in z** with coefficients that are
arbitrary arithmetic (+ - * /) of named parameters and of the period ``T``:

* **outputs** (per mode): ``y = G[mode] z``. An output not set in a mode takes
  the machine's default for it (``Machine.output("*", ...)``), else 0. Ramps are
  ``a + b t``, excitation waveforms ``A sin(w t)`` and their derivatives
  ``A w cos(w t)`` start at the mode's entry (t = 0).
* **guards**: an *atom* is ``a . z  op  0`` (``op`` one of ``> >= < <=``) or
  ``||A z||_2  op  c`` (a norm, e.g. of a force); a guard is a disjunction of
  conjunctions of atoms (``&``, ``|``, ``~`` on conditions; ``~`` by De Morgan).
  Comparisons use a tolerance of ``1e-9`` times the sum of the absolute
  contributions (``sum_j |a_j z_j|``), so ``t >= 0.5`` is robust to the
  rounding of ``k dt``. A NaN makes an atom false.
* **actions** (latches, per transition): ``r_i <- l_i . z`` for the registers the
  transition names, all evaluated on the z of the tick *before* any register
  changes.

Timing (two-phase tick, as for every block)
-------------------------------------------
``output(k)`` writes the outputs of the current mode from z at tick k. ``update(k)``
evaluates the transitions leaving the current mode *in declaration order*; the
first whose guard holds fires: its latches are applied and the new mode takes
effect at the next due tick ``k + rate`` (its entry time ``(k + rate) dt``, where
its ``t`` is 0). At most one transition fires per tick. Hence a guard
``t >= D`` fires at the first tick with ``t >= D`` and the mode lasts
``ceil(D / T) T + T``; a guard on :attr:`Machine.dwell` (``t + T``, the time the
mode will have lasted when a transition at this tick takes effect), ``dwell >= D``,
makes it last exactly ``ceil(D / T) T``. The initial mode is entered at t = 0
(clock 0). Entering a *terminal* mode ends the run after that tick (the block has
``can_stop = True``); the outputs of a terminal mode are therefore never
written during that run (read results from the registers with
``sim.get_state(name)["registers"]`` or :meth:`StateMachine.registers_of`). A
further run that starts in a terminal mode stops again after its first tick.

Logged signals (outputs after the user's, all without feedthrough):
``mode`` (index into ``modes``), ``t_mode`` (s), ``t_transition`` (entry time of
the current mode by the last transition, s; -1 before any), ``transition`` (index
of the last declared transition taken; -1 none), ``n_transitions`` and
``entry_times`` (``n_modes``: the last entry time of every mode, s; -1 never; the
initial mode 0). Logging ``mode`` gives every transition time exactly
(:meth:`StateMachine.timeline`).

Example: a two-mode timer that switches on a threshold and stops after 0.5 s ::

    m = Machine(modes=("wait", "run", "done"), inputs={"f": 1}, outputs={"y": 1},
                registers={"f0": 1}, params={"f_on": 0.2}, terminal=("done",))
    f = m.input("f")
    m.transition("wait", "run", when=f > m.param("f_on"), latch={"f0": f})
    m.transition("run", "done", when=m.dwell >= 0.5)
    m.output("run", y=m.register("f0") + 2.0 * m.time)
    block = StateMachine(m, sample_time=1e-3)
"""


from .expressions import Condition, Expr, Sym, concat
from .machine import Machine
from .table import StateMachine

__all__ = ["Machine", "StateMachine", "Expr", "Condition", "Sym", "concat"]
