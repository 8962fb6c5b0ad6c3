"""W1, W1-generic and W2 (``benchmarks.workloads``) as palpate diagrams."""

from __future__ import annotations

from palpate.blocks import (PID, DiscreteStateSpace, DiscreteTransferFunction, FirstOrderLowPass, MovingAverage, Sine,
                            Sum)
from palpate.diagrams import Diagram

from . import workloads as W


def w1_diagram(exported_reference: bool = False) -> Diagram:
    """PID position loop on the ZOH mass-spring-damper with a 40-tap moving average in the feedback.

    ``exported_reference``: the reference is the diagram's input ``ref`` (for ``sim.step(ref=...)``) and the
    plant's output its output ``y``, instead of a sine inside the diagram.
    """
    Ad, Bd, C, D = W.plant_discrete()
    d = Diagram(dt=W.DT, name="W1")
    if not exported_reference:
        d.add("ref", Sine(amplitude=1.0, frequency=W.F_REF))
    d.add("err", Sum("+-"))
    d.add("pid", PID(kp=W.KP, ki=W.KI, kd=W.KD, derivative_filter=W.NF, lower=W.UMIN, upper=W.UMAX))
    d.add("plant", DiscreteStateSpace(Ad, Bd, C, D))
    d.add("ma", MovingAverage(W.MA_TAPS))
    if exported_reference:
        d.export_input("ref", "err.u1", width=1)
        d.export_output("y", "plant.y")
    else:
        d.connect("ref.y", "err.u1")
    d.connect("ma.y", "err.u2")
    d.connect("err.y", "pid.u")
    d.connect("pid.y", "plant.u")
    d.connect("plant.y", "ma.u")
    return d


def w1_generic_diagram() -> Diagram:
    """W1 from the generic LTI blocks: a second-order DiscreteTransferFunction PID, a 2-state DiscreteStateSpace."""
    Ad, Bd, C, D = W.plant_discrete()
    num, den = W.pid_transfer_function()
    d = Diagram(dt=W.DT, name="W1-generic")
    d.add("ref", Sine(amplitude=1.0, frequency=W.F_REF))
    d.add("err", Sum("+-"))
    d.add("pid", DiscreteTransferFunction(num, den))
    d.add("plant", DiscreteStateSpace(Ad, Bd, C, D))
    d.add("ma", MovingAverage(W.MA_TAPS))
    d.connect("ref.y", "err.u1")
    d.connect("ma.y", "err.u2")
    d.connect("err.y", "pid.u")
    d.connect("pid.y", "plant.u")
    d.connect("plant.y", "ma.u")
    return d


def w2_diagram(n_blocks: int) -> tuple[Diagram, str]:
    """A sine through a chain of ``n_blocks`` first-order low-pass blocks; returns (diagram, last output)."""
    d = Diagram(dt=W.DT, name=f"W2-{n_blocks}")
    d.add("src", Sine(amplitude=1.0, frequency=W.F_REF))
    prev = "src.y"
    for i in range(n_blocks):
        d.add(f"lp{i}", FirstOrderLowPass(cutoff=W.FC))
        d.connect(prev, f"lp{i}.u")
        prev = f"lp{i}.y"
    return d, prev


def dss_chain_diagram(n_blocks: int) -> tuple[Diagram, str]:
    """W2's chain with each low-pass written as a 1x1 ``DiscreteStateSpace`` (``workloads.lowpass_ss``)."""
    A, B, C, D = W.lowpass_ss()
    d = Diagram(dt=W.DT, name=f"DSS-{n_blocks}")
    d.add("src", Sine(amplitude=1.0, frequency=W.F_REF))
    prev = "src.y"
    for i in range(n_blocks):
        d.add(f"ss{i}", DiscreteStateSpace(A, B, C, D))
        d.connect(prev, f"ss{i}.u")
        prev = f"ss{i}.y"
    return d, prev
