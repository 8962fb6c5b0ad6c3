"""Compiled code is always the code written, whatever module its values live in (issue 24, items 1 and 8).

A constant lives in its own module (``probe_consts``); the blocks' compiled
code reads it four ways: a small kernel inlined into the loop, a kernel too
large to inline (called), a kernel calling an ``@njit(cache=True)`` helper, and
an ODE right-hand side, the function of a ``Function`` block; plus an ``IntEnum`` offset and a ``namedtuple`` of
offsets from that module (the named-field mechanisms). The constant is edited
between two processes and within one; every expected value is the closed form
(``y = GAIN * u``; the ODE ``dx/dt = GAIN`` from x = 0, integrated exactly by RK4).
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

DT, STEPS, U = 0.01, 6, 1.5

CONSTS = '''
import enum
import collections

GAIN = {gain}


class Slot(enum.IntEnum):
    OUT = {slot}


Offsets = collections.namedtuple("Offsets", "out")
OFFSETS = Offsets({slot})
'''

_BIG_BODY = "\n".join(f"    t = t * 1.0 + 0.0 * {i}.0" for i in range(60))

KERNELS = f'''
import numpy as np
from numba import njit

from palpate.blocks import Block, Function, ODE
import probe_consts as consts
from probe_consts import GAIN, OFFSETS, Slot


@njit(cache=True)
def helper(v):
    return GAIN * v


@njit(cache=True)
def inline_output(k, x, u, p, y):
    y[0] = consts.GAIN * u[0]


@njit(cache=True)
def helper_output(k, x, u, p, y):
    y[0] = helper(u[0])


@njit(cache=True)
def called_output(k, x, u, p, y):
    t = u[0]
{_BIG_BODY}
    y[0] = GAIN * t


@njit(cache=True)
def enum_output(k, x, u, p, y):
    for i in range(y.size):
        y[i] = 0.0
    y[Slot.OUT] = u[0]
    y[OFFSETS.out] += 1.0


@njit(cache=True)
def rhs(t, x, u):
    return (GAIN,)


def scaled(u):
    return (GAIN * u[0],)


class Probe(Block):
    def __init__(self, kernel, width=1):
        super().__init__()
        self._kernel = kernel
        self.declare_input("u", 1)
        self.declare_output("y", width)

    @property
    def output(self):
        return self._kernel


def diagram(extra=False):
    from palpate.blocks import Constant, Gain
    from palpate.diagrams import Diagram

    d = Diagram(dt={DT})
    d.add("src", Constant({U}))
    for name, kernel, width in (("inline", inline_output, 1), ("helper", helper_output, 1),
                                ("called", called_output, 1), ("enum", enum_output, 3)):
        d.add(name, Probe(kernel, width))
        d.connect("src.y", name + ".u")
    d.add("ode", ODE.from_function(rhs, x0=[0.0]))
    d.add("function", Function(scaled))
    d.connect("src.y", "function.u")
    if extra:
        d.add("extra", Gain(2.0))
        d.connect("src.y", "extra.u")
    return d


def outputs(sim, steps):
    res = sim.run(steps=steps)
    return {{name: res[name + ".y"].tolist() for name in ("inline", "helper", "called", "enum", "ode", "function")}}
'''

SCRIPT = '''
import json, sys, warnings
sys.path.insert(0, sys.argv[1])
warnings.simplefilter("always")
import probe_kernels
print(json.dumps(probe_kernels.outputs(probe_kernels.diagram(extra=sys.argv[2] == "extra").compile(progress=False),
                                       {steps})))
'''.format(steps=STEPS)


def _expected(gain: float, slot: int) -> dict:
    k = np.arange(STEPS)
    enum_row = np.zeros(3)
    enum_row[slot] = U
    enum_row[slot] += 1.0
    return {"inline": np.full((STEPS, 1), gain * U), "helper": np.full((STEPS, 1), gain * U),
            "called": np.full((STEPS, 1), gain * U), "enum": np.tile(enum_row, (STEPS, 1)),
            "ode": (gain * DT * k)[:, None], "function": np.full((STEPS, 1), gain * U)}


def _check(got: dict, gain: float, slot: int) -> None:
    for name, want in _expected(gain, slot).items():
        np.testing.assert_allclose(np.array(got[name]), want, rtol=1e-12, atol=1e-12, err_msg=name)


def _write(folder, gain, slot):
    path = folder / "probe_consts.py"
    path.write_text(CONSTS.format(gain=gain, slot=slot))
    stat = path.stat()  # a later mtime even on a coarse clock
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 2_000_000_000 * (1 + int(gain))))


@pytest.fixture
def probe_folder(tmp_path):
    (tmp_path / "probe_kernels.py").write_text(KERNELS)
    _write(tmp_path, 2.0, 0)
    return tmp_path


PROBE_MODULES = ("probe_consts", "probe_kernels")


@pytest.fixture
def in_process(probe_folder, monkeypatch):
    """The probe modules importable in this process, with a cache of their own; imported afresh, forgotten after."""
    monkeypatch.syspath_prepend(str(probe_folder))
    monkeypatch.setenv("PALPATE_CACHE_DIR", str(probe_folder / "cache"))
    for name in PROBE_MODULES:
        sys.modules.pop(name, None)
    yield
    for name in PROBE_MODULES:
        sys.modules.pop(name, None)


def _new_process(folder, cache, extra=False):
    env = dict(os.environ, PALPATE_CACHE_DIR=str(cache), NUMBA_CACHE_DIR=str(folder / "numba"),
               PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(folder), "extra" if extra else "plain"], env=env,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def test_an_edited_constant_in_another_module_reaches_the_next_process(probe_folder):
    cache = probe_folder / "cache"
    got, _ = _new_process(probe_folder, cache)
    _check(got, 2.0, 0)
    # a broken index of a called kernel's cache entry: a warning, and the kernel compiled again
    indexes = sorted((cache / "kernels").glob("*.nbi"))
    assert indexes, "the called kernel and the helper have cache entries of their own"
    for index in indexes:
        index.write_bytes(index.read_bytes()[:20])
    got, stderr = _new_process(probe_folder, cache, extra=True)
    _check(got, 2.0, 0)
    assert "CacheWarning" in stderr and "dropped a broken compiled-code cache entry" in stderr, stderr
    _write(probe_folder, 5.0, 2)
    got, _ = _new_process(probe_folder, cache)
    _check(got, 5.0, 2)


def test_an_edited_constant_reaches_the_next_compile_in_the_same_process(in_process):
    import probe_consts
    import probe_kernels

    _check(probe_kernels.outputs(probe_kernels.diagram().compile(progress=False), STEPS), 2.0, 0)
    # the user's own dispatchers, once compiled, keep the old value: the loop never uses them
    assert probe_kernels.helper(1.0) == 2.0
    probe_consts.GAIN = 7.0      # read as consts.GAIN by the inlined kernel
    probe_kernels.GAIN = 7.0     # the global the helper, the called kernel and the rhs read
    _check(probe_kernels.outputs(probe_kernels.diagram().compile(progress=False), STEPS), 7.0, 0)


def test_linearizing_by_finite_differences_reads_the_edited_constant(in_process):
    """The linearizer runs a block's kernels outside the loop too: as the loop's copies, never stale."""
    import probe_kernels

    from palpate.blocks import Constant
    from palpate.diagrams import Diagram
    from palpate.diagrams.analysis import linearize

    def gain():  # y = GAIN * u through the helper: D of the model from u to y, by finite differences
        d = Diagram(dt=DT)
        d.add("src", Constant(U))
        d.add("helper", probe_kernels.Probe(probe_kernels.helper_output))
        d.connect("src.y", "helper.u")
        return float(np.asarray(linearize(d, inputs="helper.u", outputs="helper.y").D)[0, 0])

    assert gain() == pytest.approx(2.0, rel=1e-6)
    assert probe_kernels.helper(1.0) == 2.0  # the user's own dispatcher, compiled with the old value
    probe_kernels.GAIN = 7.0
    assert gain() == pytest.approx(7.0, rel=1e-6)


def test_the_identity_covers_enum_members_and_class_attributes():
    from palpate.diagrams.cache import kernel_fingerprint

    source = textwrap.dedent('''
        import enum
        class Off(enum.IntEnum):
            A = {a}
        class Plain:
            B = {b}
        def kernel(k, x, u, p, y):
            y[Off.A] = u[Plain.B]
    ''')

    def fingerprint(a, b):
        namespace = {"__name__": "probe_enum"}
        exec(source.format(a=a, b=b), namespace)
        return kernel_fingerprint(namespace["kernel"]).split(":")[-1]

    assert fingerprint(0, 0) == fingerprint(0, 0)
    assert fingerprint(0, 0) != fingerprint(1, 0)
    assert fingerprint(0, 0) != fingerprint(0, 1)


def test_run_block_reads_the_edited_constant(in_process):
    """The block test harness runs the loop's copies too: a helper's edited global is never served stale."""
    import probe_kernels

    from palpate.blocks.testing import run_block

    def outputs():
        return {name: run_block(probe_kernels.Probe(kernel), {"u": U}, steps=2).outputs["y"][:, 0]
                for name, kernel in (("helper", probe_kernels.helper_output),
                                     ("called", probe_kernels.called_output))}

    for name, y in outputs().items():
        np.testing.assert_allclose(y, 2.0 * U, rtol=1e-12, err_msg=name)
    assert probe_kernels.helper(1.0) == 2.0  # the user's own dispatcher, compiled with the old value
    probe_kernels.GAIN = 7.0
    for name, y in outputs().items():
        np.testing.assert_allclose(y, 7.0 * U, rtol=1e-12, err_msg=name)
