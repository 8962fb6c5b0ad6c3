"""Switch: the selected input (rounded half to even, clamped), in one run over many selects."""

import numpy as np
import pytest

from palpate.blocks import Switch
from palpate.blocks.testing import run_block


def test_switch_selects_the_rounded_clamped_input():
    rng = np.random.default_rng(0)
    n, ticks = 4, 300
    data = rng.normal(size=(n, ticks, 2))
    select = np.concatenate([rng.uniform(-2, 6, ticks - 6), [0.5, 1.5, 2.5, -0.5, 3.5, 99.0]])
    inputs = {f"u{i + 1}": data[i] for i in range(n)}
    inputs["select"] = select[:, None]
    y = run_block(Switch(n), inputs).outputs["y"]
    index = np.clip(np.round(select), 0, n - 1).astype(int)
    np.testing.assert_array_equal(y, data[index, np.arange(ticks)])


def test_a_nan_select_gives_nan_and_every_input_feeds_through():
    block = Switch(2, width=1)
    assert all(block.has_feedthrough(i, "y") for i in ("u1", "u2", "select"))
    p = run_block(block, {"u1": 1.0, "u2": 2.0, "select": 0.0}, steps=1).params
    y = np.zeros(1)
    block.output(0, np.zeros(0), np.array([1.0, 2.0, np.nan]), p, y)   # run_block refuses NaN inputs
    assert np.isnan(y[0])


@pytest.mark.parametrize("kw, match", [(dict(n=0), "Switch n must be an integer from 1 to 64"),
                                       (dict(n=2, width=0), "Switch width"), (dict(n=True), "Switch n")])
def test_bad_switches_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Switch(**kw)
