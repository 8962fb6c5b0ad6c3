"""A compiled loop always runs the kernels it was given (issue 19, item 1).

A kernel's identity is the function object: its code, its closure cells, the
global values it and its callees read, and its module file. Three ways the
old identity (module, qualname, source text) ran the wrong code:

* two kernels made by one closure factory (gains baked in as cells);
* a module-level constant edited between two processes;
* a kernel re-defined in a notebook with the same name and a new global value.

Every expected value is the closed form ``y = gain * u`` of a gain block.
"""

import json
import linecache
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
from numba import njit

from palpate.blocks import Block, Sine
from palpate.diagrams import Diagram

FREQ, DT, STEPS = 3.0, 0.01, 40


def _closed_form(gain):
    return gain * np.sin(2 * np.pi * FREQ * DT * np.arange(STEPS))


def gain_kernel(gain):
    """An output kernel ``y = gain * u`` with the gain as a closure cell."""

    @njit
    def output(k, x, u, p, y):
        for i in range(y.size):
            y[i] = gain * u[i]

    return output


class KernelGain(Block):
    """A gain whose output kernel is given per instance."""

    def __init__(self, kernel, **kw):
        super().__init__(**kw)
        self._kernel = kernel
        self.declare_input("u", 1)
        self.declare_output("y", 1)

    @property
    def output(self):
        return self._kernel


def _run(blocks: dict) -> dict:
    d = Diagram(dt=DT)
    d.add("src", Sine(frequency=FREQ))
    for name, block in blocks.items():
        d.add(name, block)
        d.connect("src.y", f"{name}.u")
    res = d.compile(progress=False).run(steps=STEPS)
    return {name: res[f"{name}.y"][:, 0] for name in blocks}


def test_closure_factory_kernels_in_one_diagram():
    out = _run({"g2": KernelGain(gain_kernel(2.0)), "g10": KernelGain(gain_kernel(10.0))})
    np.testing.assert_allclose(out["g2"], _closed_form(2.0), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(out["g10"], _closed_form(10.0), rtol=1e-13, atol=1e-13)


def test_closure_factory_kernels_in_two_diagrams():
    first = _run({"g": KernelGain(gain_kernel(2.5))})["g"]
    second = _run({"g": KernelGain(gain_kernel(10.5))})["g"]
    np.testing.assert_allclose(first, _closed_form(2.5), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(second, _closed_form(10.5), rtol=1e-13, atol=1e-13)


#: holds the ``tests`` package the module below imports its base class from
REPO = Path(__file__).resolve().parents[2]

MODULE = '''
from numba import njit

from tests.kernel_blocks import KernelBlock

GAIN = {gain}


@njit(cache=True)
def _output(k, x, u, p, y):
    y[0] = GAIN * u[0]


class ModuleGain(KernelBlock):
    output = staticmethod(_output)
'''

SCRIPT = '''
import json, sys
sys.path.insert(0, sys.argv[1])
from {module} import ModuleGain
from palpate.blocks import Sine
from palpate.diagrams import Diagram
d = Diagram(dt={dt})
d.add("src", Sine(frequency={freq}))
d.add("g", ModuleGain())
d.connect("src.y", "g.u")
print(json.dumps(d.compile(progress=False).run(steps={steps})["g.y"][:, 0].tolist()))
'''


def test_edited_module_constant_is_seen_by_a_new_process(tmp_path):
    module = "palpate_identity_probe"
    source = tmp_path / f"{module}.py"
    env = dict(os.environ, PALPATE_CACHE_DIR=str(tmp_path / "cache"), NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               PYTHONDONTWRITEBYTECODE="1",
               PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    script = SCRIPT.format(module=module, dt=DT, freq=FREQ, steps=STEPS)

    def run_in_new_process():
        proc = subprocess.run([sys.executable, "-c", script, str(tmp_path)], env=env, capture_output=True,
                              text=True, check=True)
        return np.array(json.loads(proc.stdout.strip().splitlines()[-1]))

    source.write_text(MODULE.format(gain=13.0))
    np.testing.assert_allclose(run_in_new_process(), _closed_form(13.0), rtol=1e-13, atol=1e-13)
    source.write_text(MODULE.format(gain=25.0))
    stat = source.stat()
    os.utime(source, ns=(stat.st_atime_ns, stat.st_mtime_ns + 2_000_000_000))
    np.testing.assert_allclose(run_in_new_process(), _closed_form(25.0), rtol=1e-13, atol=1e-13)


CELL = '''
from numba import njit

G = {gain}


@njit
def kernel(k, x, u, p, y):
    y[0] = G * u[0]
'''


def _notebook_cell(namespace: dict, number: int, gain: float):
    """Run a cell as IPython does: its source registered in linecache under a cell file name."""
    text = CELL.format(gain=gain)
    filename = f"<ipython-input-{number}-palpate>"
    linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
    exec(compile(text, filename, "exec"), namespace)
    return namespace["kernel"]


def test_notebook_redefinition_with_a_new_global_gives_the_new_value():
    notebook = types.ModuleType("palpate_notebook_probe")
    ns = notebook.__dict__
    first = _notebook_cell(ns, 1, 3.0)
    np.testing.assert_allclose(_run({"g": KernelGain(first)})["g"], _closed_form(3.0), rtol=1e-13, atol=1e-13)

    second = _notebook_cell(ns, 2, 7.0)
    y = np.zeros(1)
    second(0, np.zeros(0), np.array([1.0]), np.zeros(0), y)
    assert y[0] == 7.0
    np.testing.assert_allclose(_run({"g": KernelGain(second)})["g"], _closed_form(7.0), rtol=1e-13, atol=1e-13)


def test_a_global_changed_after_the_definition_reaches_the_next_compile():
    notebook = types.ModuleType("palpate_notebook_probe_2")
    kernel = _notebook_cell(notebook.__dict__, 3, 4.0)
    np.testing.assert_allclose(_run({"g": KernelGain(kernel)})["g"], _closed_form(4.0), rtol=1e-13, atol=1e-13)
    notebook.G = 9.0
    np.testing.assert_allclose(_run({"g": KernelGain(kernel)})["g"], _closed_form(9.0), rtol=1e-13, atol=1e-13)


def test_same_code_and_values_share_one_kind():
    # Two closures with equal cells are the same code: one kind, one branch of the loop.
    d = Diagram(dt=DT)
    d.add("src", Sine(frequency=FREQ))
    for name in ("a", "b"):
        d.add(name, KernelGain(gain_kernel(4.0)))
        d.connect("src.y", f"{name}.u")
    d.add("c", KernelGain(gain_kernel(5.0)))
    d.connect("src.y", "c.u")
    sim = d.compile(progress=False)
    kinds = {fb.name: fb.kind for fb in sim.layout.blocks}
    assert kinds["a"] == kinds["b"] != kinds["c"]
    res = sim.run(steps=STEPS)
    np.testing.assert_allclose(res["b.y"][:, 0], _closed_form(4.0), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(res["c.y"][:, 0], _closed_form(5.0), rtol=1e-13, atol=1e-13)


def test_a_kernel_name_does_not_reach_the_generated_code():
    # The qualname is user text; the loop's header carries only a sanitized form of it.
    import builtins

    kernel = gain_kernel(1.5)
    kernel.py_func.__qualname__ = "evil\nimport builtins; builtins.palpate_injected = True\n#"
    np.testing.assert_allclose(_run({"g": KernelGain(kernel)})["g"], _closed_form(1.5), rtol=1e-13, atol=1e-13)
    assert not hasattr(builtins, "palpate_injected")


def test_a_kernel_from_an_unregistered_module_is_compiled_without_the_disk_cache(tmp_path):
    # numba cannot rebuild such a function from its disk cache in another process (it would
    # look for a module it cannot import), so the loop holding it lives in this process only.
    import importlib.util

    source = tmp_path / "palpate_unregistered_probe.py"
    source.write_text(MODULE.format(gain=6.0))
    spec = importlib.util.spec_from_file_location("palpate_unregistered_probe", source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    d = Diagram(dt=DT)
    d.add("src", Sine(frequency=FREQ))
    d.add("g", module.ModuleGain())
    d.connect("src.y", "g.u")
    sim = d.compile(progress=False)
    assert type(sim._loop._cache).__name__ == "NullCache"
    np.testing.assert_allclose(sim.run(steps=STEPS)["g.y"][:, 0], _closed_form(6.0), rtol=1e-13, atol=1e-13)
    registered = Diagram(dt=DT)
    registered.add("src", Sine(frequency=FREQ))
    registered.add("g", KernelGain(gain_kernel(6.0)))
    registered.connect("src.y", "g.u")
    assert type(registered.compile(progress=False)._loop._cache).__name__ != "NullCache"
