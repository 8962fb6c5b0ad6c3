"""Every generic block, and the rig's robot, tissue and force sensor, in one diagram exported to C.

    python every_block.py [--ticks N]

The rig (``palpate.diagrams.exploration.rig``: robot, tissue, noisy sensor chain, position
filter, 5 kHz) around a computed-torque controller whose set-point comes from a chain of
generic blocks at 1 kHz (sources, Mux/Demux/Selector, Gain, Sum, Product, Saturation,
delays and filters, the LTI blocks, an ODE, PID, DiscreteIntegrator, a StateMachine), with
one exported input, and every other generic block on a branch of its own (noise sources,
dead zone, delay line, Function, lookup tables, quantizer, rate limiter, relay, switch,
Kalman filter, recursive least squares). The diagram is exported with ``export_c``, driven
from a C program for N ticks on random inputs, and compared with ``sim.step`` bit for bit.
Compiling it takes a while (about 30 s on a quiet machine; ODE and StateMachine kernels are
generated per block, so the loop is not cached on disk).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from numba import njit

from palpate.blocks import (
    ODE, PID, RLS, BandLimitedNoise, Chirp, Constant, DeadZone, Decimate, Delay, Demux, DiscreteIntegrator,
    DiscreteStateSpace, DiscreteTransferFunction, FirstOrderLowPass, Function, Gain, KalmanFilter, LookupTable,
    LookupTable2D, Machine, MovingAverage, Mux, Playback, Product, Quantizer, RateLimiter, Relay, Saturation, Selector,
    Sine, StateMachine, StateSpace, Step, Sum, Switch, TransferFunction, UnitDelay, WhiteNoise,
)
from palpate.diagrams import Diagram
from palpate.diagrams.exploration.rig import RigSettings, rig_diagram
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

T = 1e-3  # s, the generic blocks' period; the rig runs at 5 kHz

DRIVER = r"""
#include <stdio.h>
#include "every.h"
int main(int argc, char **argv)
{
    every_state *s = every_new();
    double in[EVERY_N_INPUTS], out[EVERY_N_OUTPUTS];
    while (fread(in, sizeof(double), EVERY_N_INPUTS, stdin) == EVERY_N_INPUTS) {
        if (every_step(s, in, out) < 0) {
            fprintf(stderr, "%s\n", every_last_error(s));
            return 1;
        }
        fwrite(out, sizeof(double), EVERY_N_OUTPUTS, stdout);
    }
    every_free(s);
    return 0;
}
"""


@njit(cache=True)
def oscillator(t, x, u, p, dx):
    dx[0] = x[1]
    dx[1] = -p[0] * x[0] + u[0]


def squash(u):
    return (np.tanh(u[0]), u[0] * u[0])


def machine() -> StateMachine:
    m = Machine(modes=("low", "high"), inputs={"u": 1}, outputs={"y": 1}, params={"on": 0.5})
    u = m.input("u")
    m.transition("low", "high", when=u > m.param("on"))
    m.transition("high", "low", when=u < -m.param("on"))
    m.output("high", y=2.0 * u)
    m.output("*", y=-1.0)
    return StateMachine(m)


def diagram() -> Diagram:
    d = Diagram(dt=2e-4)
    x = np.array([-0.05, 0.05])
    tissue = Tissue(HeightMap(x, x, np.zeros((2, 2))), StiffnessMap.uniform(x, x, 500.0), damping=20.0, friction=0.3)
    ctrl = Diagram(dt=None, name="ctrl")
    ctrl.add("ct", RigSettings().computed_torque(20.0, sample_time=T))
    for port in ("p_d", "v_d", "a_d", "f_extra", "p", "v"):
        ctrl.export_input(port, f"ct.{port}", width=3)
    ctrl.export_output("f", "ct.f")
    d.add("rig", rig_diagram(tissue, ctrl, RigSettings(), seed=3, x0=(0.0, 0.0, 1e-3)))
    kw = dict(sample_time=T)
    d.add("sine", Sine(1e-3, 2.0, **kw))
    d.add("chirp", Chirp(1e-3, 0.5, 5.0, duration=2.0, **kw))
    d.add("step", Step(0.1, 2e-3, **kw))
    d.add("play", Playback(np.linspace(0, 1e-3, 40), **kw))
    d.add("mux", Mux(3, **kw))
    d.connect("sine.y", "mux.u1")
    d.connect("chirp.y", "mux.u2")
    d.connect("step.y", "mux.u3")
    d.add("gain", Gain(0.5, **kw))
    d.connect("mux.y", "gain.u")
    d.add("sum", Sum("+-", width=3, **kw))
    d.connect("gain.y", "sum.u1")
    d.export_input("offset", "sum.u2", width=3)
    d.connect("sum.y", "rig.p_d")
    d.add("zero", Constant(np.zeros(3), **kw))
    d.connect("zero.y", "rig.v_d", "rig.a_d", "rig.f_extra")
    d.add("demux", Demux(3, **kw))
    d.connect("rig.f_sensed", "demux.u")
    d.add("prod", Product("**", **kw))
    d.connect("demux.y3", "prod.u1")
    d.connect("play.y", "prod.u2")
    d.add("sat", Saturation(-0.5, 0.5, **kw))
    d.connect("prod.y", "sat.u")
    d.add("delay", UnitDelay(rate=3, offset=1))
    d.connect("demux.y1", "delay.u")
    d.add("lp", FirstOrderLowPass(20.0, **kw))
    d.connect("demux.y2", "lp.u")
    d.add("ma", MovingAverage(8, **kw))
    d.connect("lp.y", "ma.u")
    d.add("dec", Decimate(4, **kw))
    d.connect("ma.y", "dec.u")
    d.add("dss", DiscreteStateSpace([[0.9]], [[1.0]], [[0.1]], [[0.0]], **kw))
    d.connect("dec.y", "dss.u")
    d.add("dtf", DiscreteTransferFunction([0.1], [1, -0.9], **kw))
    d.connect("dss.y", "dtf.u")
    d.add("ss", StateSpace([[0, 1], [-400, -20]], [[0], [400]], [[1, 0]], [[0]], **kw))
    d.connect("dtf.y", "ss.u")
    d.add("tf", TransferFunction([20.0], [1.0, 20.0], **kw))
    d.connect("ss.y", "tf.u")
    d.add("ode", ODE(oscillator, x0=[0.0, 0.0], inputs=1, params=[100.0], substeps=2, **kw))
    d.connect("tf.y", "ode.u")
    d.add("sel", Selector([0], **kw))
    d.connect("ode.y", "sel.u")
    d.add("pid", PID(2.0, 1.0, 0.01, 100.0, -1.0, 1.0, **kw))
    d.connect("sel.y", "pid.u")
    d.add("int", DiscreteIntegrator(1.0, lower=-1, upper=1, **kw))
    d.connect("pid.y", "int.u")
    d.add("sm", machine())
    d.connect("sat.y", "sm.u")
    add_signal_blocks(d)
    for name, source in (("p", "rig.p"), ("f", "rig.f_sensed"), ("f_raw", "rig.f_raw"), ("delay", "delay.y"),
                         ("int", "int.y"), ("sm", "sm.y"), ("sat", "sat.y"), ("fn", "fn.y"), ("switch", "switch.y"),
                         ("kf", "kf.x"), ("relay", "relay.y"), ("rls", "rls.theta")):
        d.export_output(name, source)
    return d


def add_signal_blocks(d: Diagram) -> None:
    """Noise, nonlinearities, tables, switching and a Kalman filter on a branch of their own, at 1 kHz."""
    kw = dict(sample_time=T)
    d.add("src2", Sine(0.5, 1.3, **kw))
    d.add("wn", WhiteNoise(0.1, seed=1, width=1, **kw))
    d.add("bn", BandLimitedNoise(0.01, seed=2, width=1, **kw))
    d.add("noisy", Sum("+++", **kw))
    d.connect("sine.y", "noisy.u1")
    d.connect("wn.y", "noisy.u2")
    d.connect("bn.y", "noisy.u3")
    d.add("dz", DeadZone(-0.2, 0.2, **kw))
    d.connect("noisy.y", "dz.u")
    d.add("fifo", Delay(5, **kw))
    d.connect("dz.y", "fifo.u")
    d.add("fn", Function(squash, inputs=1, outputs=2, **kw))
    d.connect("fifo.y", "fn.u")
    d.add("lut", LookupTable([-1, 0, 1], [0, 1, 4], **kw))
    d.connect("src2.y", "lut.u")
    d.add("pair", Mux(2, **kw))
    d.connect("sine.y", "pair.u1")
    d.connect("src2.y", "pair.u2")
    d.add("lut2", LookupTable2D([-1, 0, 1], [-1, 1], [[0, 1], [2, 3], [4, 5]], **kw))
    d.connect("pair.y", "lut2.u")
    d.add("quant", Quantizer(0.1, **kw))
    d.connect("lut.y", "quant.u")
    d.add("slew", RateLimiter(5.0, -5.0, **kw))
    d.connect("quant.y", "slew.u")
    d.add("relay", Relay(0.3, -0.3, **kw))
    d.connect("src2.y", "relay.u")
    d.add("switch", Switch(2, **kw))
    d.connect("slew.y", "switch.u1")
    d.connect("lut2.y", "switch.u2")
    d.connect("relay.y", "switch.select")
    d.add("kf", KalmanFilter([[1.0, T], [0.0, 1.0]], None, [[1.0, 0.0]], np.eye(2) * 1e-6, [[1e-2]], **kw))
    d.connect("noisy.y", "kf.z")
    d.add("rls", RLS(2, forgetting=0.99, **kw))
    d.connect("pair.y", "rls.h")
    d.connect("noisy.y", "rls.z")


def main(ticks: int = 5000) -> bool:
    from palpate.diagrams.export import export_c

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("every_block.py needs a C compiler (cc or gcc) on PATH")
    sim = diagram().compile(log=None, progress=False)
    inputs = np.random.default_rng(0).normal(0.0, 1e-4, (ticks, 3))
    with tempfile.TemporaryDirectory(prefix="palpate-every-block-") as tmp:
        export = export_c(sim, tmp, name="every")
        (Path(tmp) / "main.c").write_text(DRIVER)
        exe = Path(tmp) / "every"
        subprocess.run([cc, "-O2", "-I", tmp, str(Path(tmp) / "main.c"), str(export.object_path), "-lm", "-o",
                        str(exe)], check=True)
        done = subprocess.run([str(exe)], input=inputs.tobytes(), capture_output=True, check=True)
    c_out = np.frombuffer(done.stdout, dtype=np.float64).reshape(ticks, export.n_outputs)
    py_out = np.array([np.concatenate(list(sim.step(offset=inputs[k]).values())) for k in range(ticks)])
    same = bool((c_out.view(np.uint64) == py_out.view(np.uint64)).all())
    kinds = sorted({type(fb.block).__name__ for fb in sim.layout.blocks})
    print(f"{len(sim.layout.blocks)} blocks of {len(kinds)} classes ({', '.join(kinds)}):")
    print(f"  C and sim.step over {ticks} ticks: {'bit-identical' if same else 'DIFFERENT'}")
    return same


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000, help="base ticks (0.2 ms each; default 5000)")
    raise SystemExit(0 if main(parser.parse_args().ticks) else 1)
