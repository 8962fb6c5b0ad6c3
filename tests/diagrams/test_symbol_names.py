"""Compiled code cached by one process never stands in for another function of the same name (numba #10486).

numba names machine code ``<qualname>$<uid>`` with a per-process counter: a process that
compiles one ODE block's kernels afresh and then loads another ODE loop from the disk cache
(written by an earlier process, where the same counter value named the other block's kernel)
used to run the first block's kernel inside the second loop, silently (here: 1.0017 for 0.04).
Expected values are the closed form of dx_i/dt = (i + 1) u with u = 1 from x = 0 (RK4 is exact
on it): y = x before the update of the last of 5 ticks, (i + 1) * 4 * dt.
"""

import json
import os
import subprocess
import sys

import numpy as np

DT, STEPS = 0.01, 5

PROBE = '''
import json, sys
from numba import njit
from palpate.blocks import ODE, Constant
from palpate.diagrams import Diagram


@njit(cache=True)
def one(t, x, u):
    return (u[0],)


@njit(cache=True)
def three(t, x, u):
    return (u[0], 2.0 * u[0], 3.0 * u[0])


out = {}
for n in [int(a) for a in sys.argv[1].split(",")]:
    d = Diagram(dt=%r)
    d.add("src", Constant(1.0))
    d.add("ode", ODE.from_function(one if n == 1 else three, x0=[0.0] * n, inputs=1))
    d.connect("src.y", "ode.u")
    out[n] = d.compile(progress=False).run(steps=%d)["ode.y"][-1].tolist()
print(json.dumps(out))
''' % (DT, STEPS)


def _run(folder, order: str) -> dict:
    env = dict(os.environ, PALPATE_CACHE_DIR=str(folder / "cache"), NUMBA_CACHE_DIR=str(folder / "numba"),
               PYTHONPATH=str(folder), PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run([sys.executable, str(folder / "probe.py"), order], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return {int(k): v for k, v in json.loads(done.stdout.strip().splitlines()[-1]).items()}


def test_a_loop_from_the_cache_runs_its_own_kernel_beside_a_fresh_one_of_the_same_name(tmp_path):
    (tmp_path / "probe.py").write_text(PROBE)
    expected = {n: [(i + 1) * (STEPS - 1) * DT for i in range(n)] for n in (1, 3)}
    first = _run(tmp_path, "1")                # caches the one-state loop and its kernels
    np.testing.assert_allclose(first[1], expected[1], rtol=1e-12)
    second = _run(tmp_path, "3,1")             # three states compiled afresh, then the one-state loop loaded
    for n in (3, 1):
        np.testing.assert_allclose(second[n], expected[n], rtol=1e-12, err_msg=f"{n} states")
