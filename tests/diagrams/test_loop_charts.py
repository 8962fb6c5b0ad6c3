"""The analysis plots read right: units from the figure's own axes (labels, scales) and the marks where the
numbers say (a gain margin drawn in dB at the phase crossover in Hz, the drawn magnitude in dB)."""

import control
import matplotlib
import numpy as np
import pytest

from palpate.diagrams.analysis import (
    complementary_sensitivity, frequency_response, margins, nichols, nyquist, poles, sensitivity,
)
from tests.diagrams.test_loop_breaks import BREAKS, cut_reference, nested_loop

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

POINT = "ctrl.inner.meas"


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def line(ax, gid):
    found = [ln for ln in ax.get_lines() if ln.get_gid() == gid]
    assert len(found) == 1, [ln.get_gid() for ln in ax.get_lines()]
    return found[0]


def drawn_at(ax, f_hz):
    """The first curve of ``ax`` at ``f_hz``, interpolated in log frequency."""
    ln = ax.get_lines()[0]
    x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
    return float(np.interp(np.log(f_hz), np.log(x), y))


def test_margins_plot_is_db_over_hz_with_the_gain_margin_in_db():
    m = margins(nested_loop(), loop_break=POINT)
    cplt = m.plot()
    mag, phase = cplt.axes[0, 0], cplt.axes[1, 0]
    assert mag.get_ylabel() == "Magnitude [dB]" and mag.get_yscale() == "linear"
    assert phase.get_ylabel() == "Phase [deg]" and phase.get_xlabel() == "Frequency [Hz]"
    assert mag.get_xscale() == "log" and phase.get_xscale() == "log"
    gm = line(mag, "gain margin")
    np.testing.assert_allclose(gm.get_xdata(), [m.phase_crossover_hz] * 2)
    np.testing.assert_allclose(gm.get_ydata(), [0.0, -m.gain_margin_db])
    # the drawn |L| at the phase crossover is -GM dB: the curve is in dB and the axis in Hz
    assert drawn_at(mag, m.phase_crossover_hz) == pytest.approx(-m.gain_margin_db, abs=0.05)
    pm = line(phase, "phase margin")
    np.testing.assert_allclose(pm.get_xdata(), [m.gain_crossover_hz] * 2)
    low, high = pm.get_ydata()
    assert (low + 180.0) % 360.0 == pytest.approx(0.0, abs=1e-9) and high - low == pytest.approx(m.phase_margin_deg)
    assert drawn_at(phase, m.gain_crossover_hz) == pytest.approx(high, abs=0.05)
    assert f"{m.gain_margin_db:.2f} dB" in mag.get_title()
    # a second plot is a figure of its own
    assert margins(nested_loop(), loop_break="plant.y").plot().figure is not cplt.figure


def test_frequency_response_plot_draws_the_response_in_db_over_hz():
    fr = frequency_response(nested_loop(), "ctrl.ref.y", "plant.y")
    mag, phase = fr.plot().axes[:, 0]
    assert mag.get_ylabel() == "Magnitude [dB]" and mag.get_yscale() == "linear" and mag.get_xscale() == "log"
    assert phase.get_xlabel() == "Frequency [Hz]"
    x, y = mag.get_lines()[0].get_xdata(), mag.get_lines()[0].get_ydata()
    np.testing.assert_allclose(x, fr.frequency_hz)
    reference = control.frequency_response(fr.system, fr.omega[::50])
    np.testing.assert_allclose(y[::50], 20 * np.log10(np.abs(np.squeeze(reference.complex))), rtol=1e-9, atol=1e-9)


def test_sensitivity_plot_marks_its_peak_in_db_over_hz():
    for closed in (sensitivity(nested_loop(), POINT), complementary_sensitivity(nested_loop(), POINT)):
        ax = closed.plot().axes[0, 0]
        assert ax.get_ylabel() == "Magnitude [dB]" and ax.get_xlabel() == "Frequency [Hz]"
        assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
        peak = line(ax, "peak")
        left = min(ax.get_lines()[0].get_xdata())
        assert peak.get_xdata()[0] == pytest.approx(closed.peak_hz if closed.peak_hz > 0 else left)
        assert peak.get_ydata()[0] == pytest.approx(20 * np.log10(closed.peak))
        if closed.peak_hz > 0:
            assert drawn_at(ax, closed.peak_hz) == pytest.approx(closed.peak_db, abs=0.05)


def test_nichols_and_nyquist_plots_of_a_loop_transfer():
    m = margins(nested_loop(), loop_break=POINT)
    ax = m.nichols_plot().axes[0, 0]
    assert ax.get_xlabel() == "Phase [deg]" and ax.get_ylabel() == "Magnitude [dB]"
    ax2 = nyquist(cut_reference(*BREAKS[POINT][1:])).axes[0, 0]
    assert ax2.get_xlabel() == "Real axis" and ax2.get_ylabel() == "Imaginary axis" and ax2 is not ax
    assert m.nyquist_plot().axes[0, 0].figure is not ax2.figure
    assert nichols(m).axes[0, 0].get_ylabel() == "Magnitude [dB]"
    assert poles(nested_loop(), "ctrl.ref.y", "plant.y").plot() is not None


def test_plots_refuse_to_change_their_units():
    from palpate.diagrams import DiagramError

    m = margins(nested_loop(), loop_break=POINT)
    assert m.plot(dB=True, Hz=True) is not None  # what it draws anyway
    with pytest.raises(DiagramError, match="dB over Hz"):
        m.plot(dB=False)
    with pytest.raises(DiagramError, match="dB over Hz"):
        sensitivity(nested_loop(), POINT).plot(Hz=False)
