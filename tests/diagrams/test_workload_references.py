"""The benchmark workloads built from library blocks equal independent plain-Python loops."""

import numpy as np

from benchmarks import hand_fused as H
from benchmarks.palpate_workloads import w1_diagram, w2_diagram


def test_w1_pid_loop_equals_plain_python_reference():
    n = 3000
    res = w1_diagram().compile(log=["plant.y"]).run(steps=n)
    np.testing.assert_allclose(res["plant.y"][:, 0], H.w1_reference(n), rtol=0, atol=1e-12)


def test_w2_chain_equals_lfilter_chain():
    n = 2000
    d, last = w2_diagram(25)
    res = d.compile(log=[last]).run(steps=n)
    np.testing.assert_allclose(res[last][:, 0], H.w2_reference(25, n), rtol=0, atol=1e-12)
