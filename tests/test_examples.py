"""The examples a newcomer runs first do what they say."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_custom_block_matches_closed_form():
    assert _load("custom_block").main() < 1e-12


def test_closed_loop_error_is_bounded_by_the_filter_delay():
    # The 40-tap moving average delays the feedback by 19.5 ms; on a 10 mm, 1 Hz
    # sine that alone is an error amplitude of 2 pi f A tau ~ 1.2 mm. A well-tuned
    # loop stays within a few times that; an unstable or wrongly wired one does not.
    worst = _load("closed_loop").main()
    delay_error = 2 * 3.141592653589793 * 1.0 * 0.01 * 0.0195
    assert delay_error < worst < 4 * delay_error


def test_custom_block_rejects_bad_leak():
    module = _load("custom_block")
    with pytest.raises(ValueError, match=r"leak must be in \[0, 1\)"):
        module.LeakyIntegrator(leak=1.5)
