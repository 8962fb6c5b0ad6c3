"""export_c: a compiled diagram as a C object and header, driven by C programs built here.

The reference is the in-process simulator, stepped with ``sim.step`` on the same inputs:
the exported loop is the same compiled code, so every output must be the same double,
compared bit for bit. The C programs are built with the system compiler, as
position-independent executables that refuse text relocations (``-Wl,-z,text``), and
linked against libc and libm only; the tests that build one skip when no compiler exists.
"""

import importlib.util
import platform
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from palpate.blocks import ODE, Block, Decimate, FirstOrderLowPass, Gain, Sine, Sum, UnitDelay
from palpate.diagrams import Diagram, DiagramError, SimulationError
from palpate.diagrams.export import export_c

from ..kernel_blocks import KernelBlock

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "c_deploy"
CC = shutil.which("cc") or shutil.which("gcc")
NM = shutil.which("nm")
PIE = ["-O2", "-Wall", "-Werror", "-fPIE", "-pie", "-Wl,-z,text"]
X86_64 = platform.machine().lower() in ("x86_64", "amd64")
W1_TICKS = 10_000

# A C driver for any exported diagram: stdin holds ticks x N_INPUTS doubles; stdout gets, per tick,
# the N_OUTPUTS doubles and the step's return code (as a double). Optional arguments
# "AT NAME V1 V2 ..." call NAME_set_param(NAME, values) before tick AT and print its result on stderr.
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "@name@.h"

int main(int argc, char **argv)
{
    long ticks = atol(argv[1]);
    long at = argc > 3 ? atol(argv[2]) : -1;
    double values[16];
    int n = 0;
    for (int i = 4; i < argc && n < 16; i++)
        values[n++] = strtod(argv[i], NULL);
    @name@_state *s = @name@_new();
    double in[@NAME@_N_INPUTS + 1], out[@NAME@_N_OUTPUTS + 1];
    for (long k = 0; k < ticks; k++) {
        if (k == at)
            fprintf(stderr, "%d\n", @name@_set_param(s, argv[3], values, n));
        if (fread(in, sizeof(double), @NAME@_N_INPUTS, stdin) != @NAME@_N_INPUTS)
            return 3;
        double rc = @name@_step(s, in, out);
        fwrite(out, sizeof(double), @NAME@_N_OUTPUTS, stdout);
        fwrite(&rc, sizeof rc, 1, stdout);
    }
    @name@_free(s);
    return 0;
}
"""


@pytest.fixture(scope="module")
def cc():
    if CC is None:
        pytest.skip("no C compiler (cc or gcc) on PATH to build the C drivers")
    return CC


def build(cc, exe: Path, sources, includes) -> Path:
    cmd = [cc, *PIE, *[f"-I{d}" for d in includes], *map(str, sources), "-lm", "-o", str(exe)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0 and not done.stderr, f"{' '.join(cmd)}\n{done.stderr}"
    return exe


def driver(cc, export, tmp: Path) -> Path:
    source = tmp / f"drive_{export.name}.c"
    source.write_text(DRIVER.replace("@name@", export.name).replace("@NAME@", export.name.upper()))
    return build(cc, tmp / f"drive_{export.name}", [source, export.object_path], [export.header_path.parent])


def run_c(exe: Path, export, ticks: int, inputs=None, set_param=()):
    """(outputs per tick, return codes, stderr lines) of the driver."""
    data = b"" if inputs is None else np.ascontiguousarray(inputs, dtype=np.float64).tobytes()
    args = [str(exe), str(ticks), *map(str, set_param)]
    done = subprocess.run(args, input=data, capture_output=True, check=True)
    rows = np.frombuffer(done.stdout, dtype=np.float64).reshape(ticks, export.n_outputs + 1)
    return rows[:, :-1], rows[:, -1].astype(int), done.stderr.decode().split()


def run_python(sim, ticks: int, inputs=None, set_param=None):
    """The exported outputs of ``sim.step`` per tick, concatenated in export order; ``set_param``: (at, name, value)."""
    sim.reset()
    rows = []
    for k in range(ticks):
        if set_param is not None and k == set_param[0]:
            sim.set_param(set_param[1], set_param[2])
        given = {} if inputs is None else {name: inputs[k, sl] for name, sl in input_slices(sim).items()}
        out = sim.step(**given)
        rows.append(np.concatenate([out[name] for name in sim.outputs]))
    return np.array(rows)


def input_slices(sim) -> dict:
    slices, at = {}, 0
    for name in sim.inputs:
        width = sim.layout.by_name[name].p.stop - sim.layout.by_name[name].p.start
        slices[name] = slice(at, at + width)
        at += width
    return slices


def same_bits(a, b) -> bool:
    a, b = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
    return a.shape == b.shape and bool((a.view(np.uint64) == b.view(np.uint64)).all())


# -- the diagrams -----------------------------------------------------------------------------------


def load_example():
    spec = importlib.util.spec_from_file_location("c_deploy_readme_loop", EXAMPLE / "readme_loop.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def multirate_nested() -> Diagram:
    """A nested diagram at twice the base period, a held delay at rate 3 (offset 1), a decimator by 5, and
    an ODE whose right-hand side returns a new array (numba's allocation, provided in the object)."""
    inner = Diagram(dt=2e-3, name="inner")
    inner.add("lp", FirstOrderLowPass(cutoff=30.0))
    inner.add("gain", Gain(1.5))
    inner.connect("lp.y", "gain.u")
    inner.export_input("u", "lp.u", width=1)
    inner.export_output("y", "gain.y")
    d = Diagram(dt=1e-3)
    d.add("src", Sine(amplitude=1.0, frequency=7.0))
    d.add("sum", Sum("++"))
    d.export_input("u", "sum.u2", width=1)
    d.connect("src.y", "sum.u1")
    d.add("inner", inner)
    d.connect("sum.y", "inner.u")
    d.add("hold", UnitDelay(rate=3, offset=1))
    d.connect("inner.y", "hold.u")
    d.add("dec", Decimate(5))
    d.connect("hold.y", "dec.u")
    d.add("swing", ODE.from_function(_pendulum, x0=[0.5, 0.0], substeps=2))  # allocates its result every call
    d.export_output("inner", "inner.y")
    d.export_output("hold", "hold.y")
    d.export_output("dec", "dec.y")
    d.export_output("swing", "swing.y")
    return d


def _pendulum(t, x, u):
    return np.array([x[1], -9.81 * np.sin(x[0])])


@njit(cache=True)
def _trip_output(k, x, u, p, y):
    if u[0] > p[1]:
        raise ValueError("tripwire crossed")
    y[0] = u[0]


@njit(cache=True)
def _trip_update(k, x, u, p):
    x[0] += 1.0
    return 1 if x[0] == p[0] else 0


class Tripwire(Block):
    """Passes u through; asks to stop on its ``stop_at``-th tick; raises when u exceeds ``limit``."""

    output = staticmethod(_trip_output)
    update = staticmethod(_trip_update)
    can_stop = True

    def __init__(self, stop_at: float, limit: float):
        super().__init__()
        self.declare_input("u", 1)
        self.declare_output("y", 1)
        self.declare_param("stop_at", stop_at)
        self.declare_param("limit", limit)
        self.declare_state("count", [0.0])


@njit(cache=True)
def _integrate(t, x, u, p, dx):
    dx[0] = u[0]


@njit(cache=True)
def _inverse_output(k, x, u, p, y):
    a = np.empty((1, 1))
    a[0, 0] = u[0]
    y[0] = np.linalg.inv(a)[0, 0]


class Inverse(KernelBlock):
    """1 / u through np.linalg.inv: LAPACK, which only runs inside Python."""

    output = staticmethod(_inverse_output)


# -- exports shared by the tests -------------------------------------------------------------------


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("export_c")


@pytest.fixture(scope="module")
def readme(out_dir):
    sim = load_example().diagram().compile(log=None)
    return sim, export_c(sim, out_dir / "readme", name="loop")


@pytest.fixture(scope="module")
def w1(out_dir):
    from benchmarks import workloads as W
    from benchmarks.palpate_workloads import w1_diagram

    sim = w1_diagram(exported_reference=True).compile(log=None, specialize=True)
    reference = W.reference(W1_TICKS).reshape(-1, 1)
    return sim, export_c(sim, out_dir / "w1", name="w1"), reference


@pytest.fixture(scope="module")
def multirate(out_dir):
    sim = multirate_nested().compile(log=None)
    inputs = np.random.default_rng(5).normal(0.0, 0.1, (300, 1))
    return sim, export_c(sim, out_dir / "multirate", name="mr"), inputs


# -- bit-identical outputs ----------------------------------------------------------------------------


def test_the_example_program_prints_the_python_trajectory(cc, readme, tmp_path):
    sim, export = readme
    exe = build(cc, tmp_path / "loop", [EXAMPLE / "main.c", export.object_path], [export.header_path.parent])
    printed = np.loadtxt(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines())
    python = run_python(sim, W1_TICKS)
    assert printed.shape == (W1_TICKS, 3)
    assert same_bits(printed[:, 0], np.arange(W1_TICKS) * sim.dt)
    assert same_bits(printed[:, 1:], python), "out[0] is ref and out[1] the plant position y"
    assert np.abs(python[2000:, 1] - python[2000:, 0]).max() < 0.2 * 0.01, "the loop tracks its 10 mm reference"


@pytest.mark.parametrize("target", ["host", "generic"])
def test_w1_specialized_is_bit_identical_over_10000_ticks(cc, w1, out_dir, tmp_path, target):
    if target == "generic" and not X86_64:
        pytest.skip("target='generic' is any x86-64 CPU; this machine is " + platform.machine())
    sim, export, reference = w1
    if target == "generic":
        export = export_c(sim, out_dir / "w1_generic", name="w1g", target="generic")
        assert "x86-64" in export.header_path.read_text()
    outputs, codes, _ = run_c(driver(cc, export, tmp_path), export, W1_TICKS, reference)
    assert not codes.any()
    python = run_python(sim, W1_TICKS, reference)
    assert same_bits(outputs, python)
    from benchmarks.hand_fused import w1_reference

    np.testing.assert_allclose(outputs[:, 0], w1_reference(W1_TICKS), rtol=0, atol=1e-9)


def test_a_multirate_nested_diagram_with_an_input_is_bit_identical(cc, multirate, tmp_path):
    sim, export, inputs = multirate
    outputs, codes, _ = run_c(driver(cc, export, tmp_path), export, len(inputs), inputs)
    python = run_python(sim, len(inputs), inputs)
    assert not codes.any() and same_bits(outputs, python)
    held = python[:, 1]
    assert np.array_equal(held[1:], np.repeat(held[1::3], 3)[:len(held) - 1]), "hold changes every 3rd tick from 1"
    energy = 0.5 * python[:, 4] ** 2 + 9.81 * (1 - np.cos(python[:, 3]))
    assert np.ptp(energy) < 1e-6 * energy[0], "the pendulum keeps its energy (RK4, 2 substeps of 1 ms)"


def test_the_rigs_robot_tissue_and_sensor_are_bit_identical(cc, out_dir, tmp_path):
    """The rig of tests/system/test_rig.py (same blocks, so the same compiled loop), noise on, origin set from C."""
    from palpate.blocks import Constant
    from palpate.diagrams.exploration.rig import BASE_PERIOD, CONTROL_PERIOD, RigSettings, rig_diagram
    from palpate.plants.fields import HeightMap, StiffnessMap
    from palpate.plants.tissue import Tissue

    x = np.array([-0.05, 0.05])
    tissue = Tissue(HeightMap(x, x, np.zeros((2, 2))), StiffnessMap.uniform(x, x, 500.0), damping=20.0, friction=0.3)
    push = Diagram(dt=None, name="push")
    push.add("push", Constant([0.0, 0.0, -0.5], sample_time=CONTROL_PERIOD))
    push.export_output("f", "push.y")
    origin = np.array([2e-3, -1e-3, 0.5e-3])
    d = Diagram(dt=BASE_PERIOD, name="rig_test")
    d.add("rig", rig_diagram(tissue, push, RigSettings(), seed=7, x0=(0.0, 0.0, -origin[2])))
    for name in ("p", "f_sensed", "f_raw"):
        d.export_output(name, f"rig.{name}")
    sim = d.compile(log=None, progress=False)
    export = export_c(sim, out_dir / "rig", name="rig")
    ticks = 3000
    outputs, codes, said = run_c(driver(cc, export, tmp_path), export, ticks, None, (0, "rig.origin.value", *origin))
    python = run_python(sim, ticks, None, (0, "rig.origin.value", origin))
    assert said == ["0"] and not codes.any() and same_bits(outputs, python)
    assert python[-1, 5] > 0.3, "the probe presses into the tissue: it pushes back"


# -- the header and set_param ------------------------------------------------------------------------


def test_the_header_documents_ports_and_every_parameter_as_laid_out(multirate):
    sim, export, _ = multirate
    text = export.header_path.read_text()
    assert "#define MR_N_INPUTS  1" in text and "#define MR_N_OUTPUTS 5" in text
    assert re.search(r"#define MR_DT\s+0\.001\b", text)
    for name in ("mr_new(void)", "mr_reset(mr_state *s)", "mr_step(mr_state *s, const double *in, double *out)",
                 "mr_last_error(const mr_state *s)", "mr_free(mr_state *s)",
                 "mr_set_param(mr_state *s, const char *param, const double *values, int n)"):
        assert name in text
    assert re.search(r"in\[0\.\.1\)\s+u\b", text)
    for at, name in enumerate(["inner", "hold", "dec"]):
        assert re.search(rf"out\[{at}\.\.{at + 1}\)\s+{name}\b", text)
    assert re.search(r"out\[3\.\.5\)\s+swing\s+\(width 2\)", text)
    for block in sim.layout.blocks:
        offset = block.p.start
        for param, value in block.block.params.items():
            line = re.search(rf"^ \*\s+{re.escape(block.name)}\.{param}\s+width (\d+)\s+(.*)$", text, re.M)
            assert line and int(line.group(1)) == value.size, f"{block.name}.{param} missing from the header"
            if type(block.block).__name__ in ("Sine", "FirstOrderLowPass", "Decimate", "ODE"):  # they pack in Python
                assert f"packed by Python with its block into P[{block.p.start}..{block.p.stop})" in line.group(2)
            else:
                assert line.group(2).startswith(f"offset {offset} "), line.group(0)
            offset += value.size


def test_set_param_in_c_matches_sim_set_param(cc, multirate, tmp_path):
    sim, export, inputs = multirate
    exe = driver(cc, export, tmp_path)
    outputs, codes, said = run_c(exe, export, len(inputs), inputs, (150, "inner.gain.gain", 2.5))
    try:
        python = run_python(sim, len(inputs), inputs, (150, "inner.gain.gain", 2.5))
    finally:
        sim.set_param("inner.gain.gain", 1.5)
    assert said == ["0"] and not codes.any() and same_bits(outputs, python)
    assert not same_bits(outputs, run_python(sim, len(inputs), inputs)), "the new gain changed the run"
    for args, code in [(("sum.signs", 1, -1), "0"), (("inner.lp.cutoff", 10.0), "-2"), (("nope.gain", 1.0), "-1"),
                       (("inner.gain.gain", 1.0, 2.0), "-1"), (("inner.gain.gain", "nan"), "-3"),
                       (("inner.gain.gain", "inf"), "-3")]:
        assert run_c(exe, export, 2, inputs[:2], (1, *args))[2] == [code], args


# -- stops, errors, reset -----------------------------------------------------------------------------


ERRORS_DRIVER = r"""
#include <stdio.h>
#include <math.h>
#include "trip.h"

static void step(trip_state *s, long k, double u, double w)
{
    double in[2] = {u, w}, out[TRIP_N_OUTPUTS];
    int rc = trip_step(s, in, out);
    printf("%ld %d %s\n", k, rc, rc ? trip_last_error(s) : "-");
}

int main(void)
{
    trip_state *s = trip_new();
    for (long k = 0; k < 10; k++) step(s, k, 0.0, 0.0);
    step(s, 10, 5.0, 0.0);
    step(s, 11, 0.0, 0.0);
    trip_reset(s);
    step(s, 0, 0.0, 0.0);
    step(s, 1, 0.0, INFINITY);
    trip_free(s);
    return 0;
}
"""


def test_a_stop_a_raising_kernel_and_reset_behave_as_in_python(cc, out_dir, tmp_path):
    d = Diagram(dt=1e-3)
    d.add("trip", Tripwire(stop_at=4.0, limit=1.0))
    d.add("ode", ODE(_integrate, x0=[0.0], inputs=1))
    d.export_input("u", "trip.u", width=1)
    d.export_input("w", "ode.u", width=1)
    d.export_output("y", "trip.y")
    d.export_output("x", "ode.y")
    sim = d.compile(log=None)
    export = export_c(sim, out_dir / "trip", name="trip")
    source = tmp_path / "errors.c"
    source.write_text(ERRORS_DRIVER)
    exe = build(cc, tmp_path / "errors", [source, export.object_path], [export.header_path.parent])
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    codes = [int(line.split()[1]) for line in lines]
    assert codes == [0, 0, 0, 1, 0, 0, 0, 0, 0, 0, -1, -2, 0, -1]
    assert "tick 3" in lines[3] and "'trip'" in lines[3]
    assert "tick 10" in lines[10] and "ValueError: tripwire crossed" in lines[10] and "'trip' (Tripwire)" in lines[10]
    assert "trip_reset" in lines[11]
    assert "tick 1" in lines[13] and "ODEError" in lines[13] and "'ode' (ODE)" in lines[13]

    for _ in range(3):
        sim.step(u=0.0, w=0.0)
    assert sim.stopped_by is None
    sim.step(u=0.0, w=0.0)
    assert sim.stopped_by == "trip" and sim.k == 4
    for _ in range(6):
        sim.step(u=0.0, w=0.0)
    with pytest.raises(SimulationError, match="tripwire crossed"):
        sim.step(u=5.0, w=0.0)
    sim.reset()
    sim.step(u=0.0, w=0.0)
    with pytest.raises(SimulationError, match="ODEError|non-finite|NaN or inf"):
        sim.step(u=0.0, w=np.inf)


# -- what the object needs and defines -----------------------------------------------------------------


PYTHON_OR_NUMBA = re.compile(r"^(_?Py|NRT_|numba_)")


def test_a_raise_is_attributed_to_its_block_whatever_path_the_loop_was_compiled_at():
    """numba pickles the source's absolute path with each raise: a loop served from a cache written in another
    checkout holds other bytes for the same raise, and must still name the block (CI compiles at /check/...)."""
    import pickle

    from palpate.diagrams.export import _exception_key

    def pickled(path, line=190, args=(1, 2.5)):
        return pickle.dumps((ValueError, args, ("commit", path, line)))

    here = _exception_key(pickled("/work/main/blocks/ode.py"))
    assert _exception_key(pickled("/check/work/main/blocks/ode.py")) == here
    assert _exception_key(pickled("/work/main/blocks/ode.py", line=191)) != here
    assert _exception_key(pickled("/work/main/blocks/other.py")) != here
    assert _exception_key(pickled("/work/main/blocks/ode.py", args=(2, 2.5))) != here


def test_the_object_needs_only_libc_and_libm_and_defines_only_its_prefix(cc, readme, multirate):
    if NM is None:
        pytest.skip("no nm on PATH to list the object's symbols")
    for export in (readme[1], multirate[1]):
        undefined = subprocess.run([NM, "-u", str(export.object_path)], capture_output=True, text=True,
                                   check=True).stdout.split()
        undefined = [s for s in undefined if s != "U"]
        assert not [s for s in undefined if PYTHON_OR_NUMBA.match(s)], undefined
        defined = subprocess.run([NM, "-g", "--defined-only", str(export.object_path)], capture_output=True,
                                 text=True, check=True).stdout.split()[2::3]
        assert defined and all(s.startswith(export.name + "_") for s in defined), defined
        api = {f"{export.name}_{f}" for f in ("new", "reset", "step", "last_error", "free", "set_param")}
        assert set(defined) == api


def test_two_exported_diagrams_link_into_one_program(cc, readme, w1, tmp_path):
    (loop_sim, loop), (w1_sim, w1_export, reference) = readme, w1
    source = tmp_path / "both.c"
    source.write_text(r"""
#include <stdio.h>
#include "loop.h"
#include "w1.h"
int main(void)
{
    loop_state *a = loop_new();
    w1_state *b = w1_new();
    double r, ya[LOOP_N_OUTPUTS], yb[W1_N_OUTPUTS];
    while (fread(&r, sizeof r, 1, stdin) == 1) {
        if (loop_step(a, NULL, ya) != 0 || w1_step(b, &r, yb) != 0) return 1;
        fwrite(ya, sizeof(double), LOOP_N_OUTPUTS, stdout);
        fwrite(yb, sizeof(double), W1_N_OUTPUTS, stdout);
    }
    loop_free(a);
    w1_free(b);
    return 0;
}
""")
    exe = build(cc, tmp_path / "both", [source, loop.object_path, w1_export.object_path],
                [loop.header_path.parent, w1_export.header_path.parent])
    ticks = 2000
    out = subprocess.run([str(exe)], input=reference[:ticks].tobytes(), capture_output=True, check=True).stdout
    rows = np.frombuffer(out, dtype=np.float64).reshape(ticks, 3)
    assert same_bits(rows[:, :2], run_python(loop_sim, ticks))
    assert same_bits(rows[:, 2:], run_python(w1_sim, ticks, reference[:ticks]))


# -- refusals ---------------------------------------------------------------------------------------------


def test_a_block_that_needs_python_is_refused_by_name(tmp_path):
    d = Diagram(dt=1e-3)
    d.add("src", Sine())
    d.add("inv", Inverse())
    d.connect("src.y", "inv.u")
    with pytest.raises(DiagramError, match="cannot run without Python") as err:
        export_c(d, tmp_path, name="inv")
    assert "'inv' (Inverse)" in str(err.value) and "np.linalg" in str(err.value)
    assert "'src'" not in str(err.value)
    assert not list(tmp_path.iterdir()), "nothing is written"


@pytest.mark.parametrize("name", ["2loop", "int", "my-loop", "__loop", "", "loop\u00e9", None])
def test_the_name_must_be_a_c_identifier(readme, tmp_path, name):
    with pytest.raises(ValueError, match="C identifier"):
        export_c(readme[0], tmp_path, name=name)


def test_the_target_is_host_or_generic(readme, tmp_path):
    with pytest.raises(ValueError, match="target.*'host', 'generic'.*'arm64'"):
        export_c(readme[0], tmp_path, target="arm64")
    with pytest.raises(ValueError, match="Diagram or a compiled Simulator"):
        export_c("loop.py", tmp_path)


def test_palpate_export_takes_a_saved_diagram_or_a_function(cc, readme, tmp_path, capsys):
    from palpate.diagrams.exploration.cli import main

    saved = tmp_path / "readme.toml"
    load_example().diagram().save(saved)
    assert main(["export", str(saved), "-o", str(tmp_path / "saved")]) == 0
    assert main(["export", f"{EXAMPLE / 'readme_loop.py'}:diagram", "-o", str(tmp_path / "fn"), "--name", "fn"]) == 0
    assert (tmp_path / "fn" / "fn.o").is_file() and "FN_N_OUTPUTS 2" in (tmp_path / "fn" / "fn.h").read_text()
    assert main(["export", "no_such_module_here:diagram", "-o", str(tmp_path / "x")]) == 2
    assert main(["export", str(saved), "-o", str(tmp_path / "x"), "--name", "9lives"]) == 2
    assert "C identifier" in capsys.readouterr().err
    exe = build(cc, tmp_path / "loop", [EXAMPLE / "main.c", tmp_path / "saved" / "loop.o"], [tmp_path / "saved"])
    printed = np.loadtxt(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines())
    assert same_bits(printed[:, 1:], run_python(readme[0], W1_TICKS)), "the saved diagram runs the README loop"


def test_export_help_imports_no_numba_or_numpy():
    code = ("import sys\n"
            "from palpate.diagrams.exploration.cli import main\n"
            "try:\n"
            "    main(['export', '--help'])\n"
            "except SystemExit:\n"
            "    pass\n"
            "print(sorted(m for m in ('numba', 'numpy', 'llvmlite') if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "FILE_OR_MODULE:FUNCTION" in done.stdout and done.stdout.strip().splitlines()[-1] == "[]"
