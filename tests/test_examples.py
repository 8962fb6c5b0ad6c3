"""The examples a newcomer runs first do what they say."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_custom_block_matches_closed_form():
    assert _load("custom_block").main() < 1e-12


def test_closed_loop_equals_the_plain_python_w1_loop_scaled():
    # The example is the benchmark workload W1 (same plant, gains, filter) with a
    # 10 mm instead of a 1 m reference: by linearity, 0.01 times W1's trajectory.
    from benchmarks.hand_fused import w1_reference

    res = _load("closed_loop").main()
    np.testing.assert_allclose(res["plant.y"][:, 0], 0.01 * w1_reference(len(res)), rtol=0, atol=1e-14)


def test_custom_block_rejects_bad_leak():
    module = _load("custom_block")
    with pytest.raises(ValueError, match=r"leak must be in \[0, 1\)"):
        module.LeakyIntegrator(leak=1.5)
