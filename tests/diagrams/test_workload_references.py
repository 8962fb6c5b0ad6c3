"""The benchmark workloads built from library blocks equal independent plain-Python loops."""

import numpy as np

from benchmarks import hand_fused as H
from benchmarks.palpate_workloads import w1_diagram, w1_generic_diagram, w2_diagram


def test_w1_pid_loop_equals_plain_python_reference():
    n = 3000
    res = w1_diagram().compile(log=["plant.y"]).run(steps=n)
    np.testing.assert_allclose(res["plant.y"][:, 0], H.w1_reference(n), rtol=0, atol=1e-12)


def test_w1_generic_equals_its_hand_fused_loop_and_w1():
    """The generic-LTI W1 runs the hand-fused loop's recursions; its PID transfer function is W1's PID exactly,
    so the hand-fused loop also equals W1's plain-Python reference up to the rounding of the two forms."""
    n = 3000
    res = w1_generic_diagram().compile(log=["plant.y"]).run(steps=n)
    hand = H.w1_generic_hand_fused(n)
    np.testing.assert_allclose(res["plant.y"][:, 0], hand, rtol=0, atol=1e-12)
    np.testing.assert_allclose(hand, H.w1_reference(n), rtol=0, atol=1e-10)


def test_w2_chain_equals_lfilter_chain():
    n = 2000
    d, last = w2_diagram(25)
    res = d.compile(log=[last]).run(steps=n)
    np.testing.assert_allclose(res[last][:, 0], H.w2_reference(25, n), rtol=0, atol=1e-12)
