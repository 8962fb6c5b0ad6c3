"""The README's cascade (position PID around a velocity PI on a DC motor, a torque limit, a speed filter;
controller at 1 kHz, motor at 10 kHz) one loop at a time, against python-control models built by hand.

The references: every part from its closed form at the controller's 1 ms period (the motor by
control.sample_system with a zero-order hold, which is what the lifted 10 kHz motor is under a
1 kHz hold; the saturation in its linear range is 1), joined by control.interconnect with the one
connection of the loop under study cut and every other loop closed.
"""

import copy
import re
import runpy
from pathlib import Path

import control
import matplotlib
import numpy as np
import pytest

from palpate.diagrams.analysis import linearize, margins

matplotlib.use("Agg")

README = Path(__file__).resolve().parents[2] / "README.md"
T = 1e-3
J, B_VISCOUS = 1e-4, 1e-3
KP_POS, KP_VEL, KI_VEL, CUTOFF = 30.0, 0.02, 0.8, 200.0


def parts() -> list:
    z = control.tf([1.0, 0.0], [1.0], T)
    motor = control.sample_system(control.ss([[0, 1], [0, -B_VISCOUS / J]], [[0], [1 / J]], np.eye(2), 0), T, "zoh")
    a = 1.0 - np.exp(-2 * np.pi * CUTOFF * T)
    return [
        control.ss(motor, inputs="tau", outputs=["th", "om"], name="motor"),
        control.ss(a * z / (z - (1 - a)), inputs="om_in", outputs="om_f", name="lpf"),
        control.ss([], [], [], [[KP_POS]], T, inputs="pe", outputs="vref", name="pos"),
        control.ss(KP_VEL + KI_VEL * T / (z - 1), inputs="ve", outputs="tau_c", name="vel"),
        control.ss([], [], [], [[1.0]], T, inputs="tau_c_in", outputs="tau_s", name="sat"),
        control.ss([], [], [], [[-1.0]], T, inputs="th_in", outputs="pe_out", name="perr"),  # 0 - angle
        control.ss([], [], [], [[1.0, -1.0]], T, inputs=["vref_in", "omf_in"], outputs="ve_out", name="verr"),
    ]


CONNECTIONS = {
    "motor.tau": "sat.tau_s", "lpf.om_in": "motor.om", "perr.th_in": "motor.th", "pos.pe": "perr.pe_out",
    "verr.vref_in": "pos.vref", "verr.omf_in": "lpf.om_f", "vel.ve": "verr.ve_out", "sat.tau_c_in": "vel.tau_c",
}
LOOPS = {"ctrl.speed": ("lpf.om_in", "motor.om"), "ctrl.angle": ("perr.th_in", "motor.th")}


def loop_reference(point: str) -> control.StateSpace:
    reader, driver = LOOPS[point]
    kept = [[dst, src] for dst, src in CONNECTIONS.items() if dst != reader]
    return -control.interconnect(parts(), connections=kept, inplist=[reader], outlist=[driver])


@pytest.fixture(scope="module")
def cascade(tmp_path_factory):
    """The README snippet run as a script, with what it printed."""
    import contextlib
    import io

    import matplotlib.pyplot as plt

    code = re.search(r"<!-- tested: cascade -->\n```python\n(.*?)\n```", README.read_text(encoding="utf-8"), re.S)
    assert code, "README.md has no python block after <!-- tested: cascade -->"
    script = tmp_path_factory.mktemp("cascade") / "readme_cascade.py"
    script.write_text(code.group(1) + "\n", encoding="utf-8")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        ns = runpy.run_path(str(script), run_name=script.stem)
    plt.close("all")
    return ns, out.getvalue()


def response(sys, w):
    return np.asarray(control.frequency_response(sys, w).complex).reshape(-1)


@pytest.mark.parametrize("point", list(LOOPS))
def test_each_loop_with_the_other_closed_equals_the_hand_built_loop(cascade, point):
    ns, _ = cascade
    m = ns["loops"][point]
    ref = loop_reference(point)
    assert m.system.dt == pytest.approx(T)  # lifted to the controller's period without period=
    w = np.logspace(-1, np.log10(np.pi / T) - 1e-9, 300)
    ours, want = response(m.system, w), response(ref, w)
    np.testing.assert_array_less(np.abs(ours - want), 1e-8 * np.maximum(np.abs(want), 1e-4 * np.abs(want).max()))
    # python-control's margins of the reference's response on a dense grid below Nyquist (its polynomial
    # method misplaces the inner loop's phase crossover: this loop's transfer-function form is ill-conditioned)
    dense = control.frd(ref, np.logspace(-1, np.log10(np.pi / T) - 1e-6, 20000))
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(dense, returnall=True)
    wpc, gm = np.asarray(wpc), np.asarray(gm)
    # the crossing at Nyquist (z = -1) is off that grid; it is checked apart
    nyquist = m.all_phase_crossovers_hz * 2 * np.pi >= np.pi / T * (1 - 1e-9)
    order = np.argsort(m.all_phase_crossovers_hz[~nyquist])
    np.testing.assert_allclose(m.all_phase_crossovers_hz[~nyquist][order] * 2 * np.pi, np.sort(wpc), rtol=1e-5)
    np.testing.assert_allclose(m.all_gain_margins[~nyquist][order], gm[np.argsort(wpc)], rtol=1e-5)
    L_nyquist = complex(np.squeeze(control.evalfr(ref, -1.0)))
    assert nyquist.sum() == 1 and L_nyquist.real < 0 and abs(L_nyquist.imag) < 1e-9 * abs(L_nyquist)
    assert m.all_gain_margins[nyquist][0] == pytest.approx(1 / abs(L_nyquist), rel=1e-7)
    np.testing.assert_allclose(np.sort(m.all_phase_margins_deg), np.sort(pm), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.sort(m.all_gain_crossovers_hz * 2 * np.pi), np.sort(wgc), rtol=1e-5)
    assert m.stable and np.all(np.abs(np.linalg.eigvals(control.feedback(ref, 1).A)) < 1)


def test_the_inner_loop_is_conditionally_stable_and_the_table_says_so(cascade):
    """With the position loop closed, the speed loop's phase crosses -180 deg where |L| > 1: a gain *decrease*
    destabilizes it (a negative margin in dB), as the closed loop's poles confirm."""
    ns, _ = cascade
    inner = ns["loops"]["ctrl.speed"]
    ref = loop_reference("ctrl.speed")
    assert inner.gain_margin_db < 0
    for factor, stable in ((inner.gain_margin * 0.95, False), (inner.gain_margin * 1.05, True)):
        radius = np.abs(np.linalg.eigvals(control.feedback(factor * ref, 1).A)).max()
        assert (radius < 1) == stable, (factor, radius)
    table = ns["loops"].to_pandas()
    assert list(table.columns) == ["break", "gain_margin_db", "phase_margin_deg", "gain_crossover_hz",
                                   "phase_crossover_hz", "stability_margin"]
    assert list(table["break"]) == ["ctrl.speed", "ctrl.angle"]


def test_sensitivities_of_the_cascade_equal_control_feedback(cascade):
    ns, _ = cascade
    L = loop_reference("ctrl.angle")
    w = np.logspace(-1, np.log10(np.pi / T) - 1e-9, 300)
    for ours, ref in ((ns["S"], control.feedback(1, L)), (ns["T"], control.feedback(L, 1))):
        got, want = response(ours.system, w), response(ref, w)
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-10)
    dm = ns["disk"]
    alpha, _, pm = control.disk_margins(loop_reference("ctrl.speed"), dm.omega)
    assert dm.alpha == pytest.approx(alpha, rel=1e-4) and dm.phase_margin_deg == pytest.approx(pm, rel=1e-4)


def test_the_readme_prints_what_the_snippet_prints(cascade):
    _, printed = cascade
    text = README.read_text(encoding="utf-8")
    block = re.search(r"<!-- tested: cascade -->.*?It prints\n\n```\n(.*?)\n```", text, re.S)
    assert block, "the README shows the cascade's output after 'It prints'"
    assert printed.strip().splitlines() == block.group(1).strip().splitlines()


def test_the_lifted_model_and_the_fast_rate_model_differ_as_the_readme_says(cascade):
    """The same controller every 0.1 ms: the README's fast-rate margins."""
    ns, _ = cascade
    d = copy.deepcopy(ns["d"])
    d.blocks["ctrl"].dt = 1e-4
    fast = {p: linearize(d, loop_break=p) for p in LOOPS}
    pm = [margins(fast[p]).phase_margin_deg for p in LOOPS]
    gm = [margins(fast[p]).gain_margin_db for p in LOOPS]
    assert fast["ctrl.angle"].dt == pytest.approx(1e-4)
    np.testing.assert_allclose(pm, [71.2, 86.2], atol=0.05)
    np.testing.assert_allclose(gm, [-18.1, 47.5], atol=0.05)
