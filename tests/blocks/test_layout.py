"""Kernel offsets generated from declarations (blocks/layout.py), against the closed form.

The offset of field i is the cumulative sum of the sizes before it (Eq. 1 of the module);
a block whose declarations disagree with its layout is refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest

from palpate.blocks import Block
from palpate.blocks.layout import Fields


def test_offsets_are_the_cumulative_sums_of_the_sizes():
    rng = np.random.default_rng(0)
    sizes = rng.integers(0, 50, 12)
    names = [f"f{i}" for i in range(sizes.size)]
    layout = Fields("random", *zip(names, (int(s) for s in sizes)))
    expected = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    assert layout.offset(*names) == tuple(int(e) for e in expected)
    assert layout.size == int(sizes.sum())
    assert [layout.end(n) for n in names] == [int(e) for e in np.cumsum(sizes)]
    assert list(layout.sizes().values()) == [int(s) for s in sizes]


def test_nested_records_and_keyword_fields():
    inner = Fields("contact", ("anchor", 3), ("attached", 1), ("arm", 3))
    outer = Fields("state", ("a", 2), ("surface", inner), walls=2 * inner.size, active=1)
    assert outer.offset("surface") == 2
    assert outer.offset("surface.attached") == 2 + 3
    assert outer.offset("surface.arm") == 2 + 4
    assert outer.offset("walls", "active") == (9, 23)
    assert outer.size == 24
    with pytest.raises(ValueError, match="not a nested record"):
        outer.offset("walls.x")
    with pytest.raises(ValueError, match="unknown field 'nope'"):
        outer.offset("surface.nope")


def test_fields_after_a_variable_field_have_no_constant_offset():
    layout = Fields("monitor state", ("header", 8), ("ring", None), ("table", None))
    assert layout.offset("header", "ring") == (0, 8)
    with pytest.raises(ValueError, match="'table' follows a variable-size field"):
        layout.offset("table")
    with pytest.raises(ValueError, match="not fixed"):
        layout.size
    parts = layout.split(np.arange(15.0), ring=4, table=3)
    np.testing.assert_array_equal(parts["ring"], [8, 9, 10, 11])
    np.testing.assert_array_equal(parts["table"], [12, 13, 14])


def test_pack_concatenates_in_layout_order_and_checks_sizes_by_name():
    layout = Fields("kernel parameters", ("gain", 1), ("w", 3), ("tail", None))
    np.testing.assert_array_equal(layout.pack(tail=[7.0, 8.0], w=[1, 2, 3], gain=0.5), [0.5, 1, 2, 3, 7, 8])
    with pytest.raises(ValueError, match="kernel parameters: field 'w' takes 3 values, got 2"):
        layout.pack(gain=1.0, w=[1.0, 2.0], tail=[])
    with pytest.raises(ValueError, match="no value for field 'tail'"):
        layout.pack(gain=1.0, w=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="unknown field 'extra'"):
        layout.pack(gain=1.0, w=[1.0, 2.0, 3.0], tail=[], extra=1.0)


@pytest.mark.parametrize("bad, match", [
    (("a", -1), "size of field 'a' must be"),
    (("a", 2.5), "size of field 'a' must be"),
    (("a", True), "size of field 'a' must be"),
    (("1a", 1), "identifiers"),
])
def test_bad_layouts_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        Fields("bad", bad)


def test_a_field_named_twice_is_refused():
    with pytest.raises(ValueError, match="twice: field 'a' appears twice"):
        Fields("twice", ("a", 1), ("a", 2))


_STATE = Fields("Probe state", ("position", 3), ("count", 1), ("table", None))
_OUTPUTS = Fields("Probe outputs", ("y", 3), ("flag", 1))


class Probe(Block):
    """A block that declares its states and outputs by hand, then checks them against the layouts."""

    def __init__(self, states, outputs=(("y", 3), ("flag", 1))):
        super().__init__()
        for name, size in states:
            self.declare_state(name, np.zeros(size))
        for name, width in outputs:
            self.declare_output(name, width)
        _STATE.check(self, "state")
        _OUTPUTS.check(self, "output")


def test_declarations_that_match_the_layout_are_accepted():
    Probe([("position", 3), ("count", 1), ("table", 17)])


@pytest.mark.parametrize("states, match", [
    ([("position", 2), ("count", 1), ("table", 4)], r"Probe: state 'position' has 2 values but the kernel layout "
                                                    r"\(Probe state\) gives it 3"),
    ([("count", 1), ("position", 3), ("table", 4)], r"Probe: state 'position' is at position 0 of the kernel layout "
                                                    r"\(Probe state\) but declared at position 1"),
    ([("position", 3), ("count", 1)], r"Probe: state 'table' of the kernel layout \(Probe state\) is not declared"),
    ([("position", 3), ("count", 1), ("table", 4), ("extra", 1)], r"Probe: state 'extra' is declared but not in "
                                                                  r"the kernel layout"),
    ([("position", 3), ("counter", 1), ("table", 4)], r"Probe: state 'count' .* not declared; position 1 holds "
                                                      r"'counter'"),
])
def test_a_mismatch_between_declaration_and_layout_names_the_block_and_the_field(states, match):
    with pytest.raises(ValueError, match=match):
        Probe(states)


def test_an_output_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match=r"Probe: output 'flag' has 2 values but the kernel layout"):
        Probe([("position", 3), ("count", 1), ("table", 0)], outputs=(("y", 3), ("flag", 2)))


def test_variable_sizes_can_be_checked_too():
    block = Probe([("position", 3), ("count", 1), ("table", 5)])
    _STATE.check(block, "state", table=5)
    with pytest.raises(ValueError, match="state 'table' has 5 values but the kernel layout .* gives it 6"):
        _STATE.check(block, "state", table=6)
    with pytest.raises(ValueError, match="'count' has the fixed size 1"):
        _STATE.check(block, "state", count=2)


class Declared(Block):
    def __init__(self, **initial):
        super().__init__()
        _STATE.declare_states(self, nonfinite=("table",), **initial)
        _OUTPUTS.declare_outputs(self, units={"y": "m"})


def test_declaring_from_the_layout_keeps_its_order_and_sizes():
    b = Declared(table=np.ones(4), count=2.0, position=0.0)
    assert list(b.states) == ["position", "count", "table"]
    np.testing.assert_array_equal(b.states["position"], [0.0, 0.0, 0.0])
    assert b.nonfinite_states == {"table"}
    assert [(n, p.width, p.unit) for n, p in b.outputs.items()] == [("y", 3, "m"), ("flag", 1, None)]
    with pytest.raises(ValueError, match="Declared: state 'position' has 2 values"):
        Declared(table=np.ones(4), count=2.0, position=[1.0, 2.0])
    with pytest.raises(ValueError, match="Declared: no initial value for state 'count'"):
        Declared(table=np.ones(4), position=0.0)


# -- offsets by name, sizes per channel or by a count ----------------------------------------


def test_at_gives_the_offsets_by_name_and_nested_records_their_start():
    inner = Fields("contact", ("anchor", 3), ("attached", 1))
    layout = Fields("state", ("a", 2), ("surface", inner), ("b", 1))
    at = layout.at
    assert (at.a, at.surface.start, at.surface.anchor, at.surface.attached, at.b) == (0, 2, 2, 5, 6)
    assert at.b == layout.offset("b") and at.surface.attached == layout.offset("surface.attached")


def test_count_sized_fields_resolve_to_the_cumulative_sums():
    rng = np.random.default_rng(1)
    state = Fields("MovingAverage state", ("ring", ("n", "w")), ("sum", "w"), ("position", 1), ("tail", "2*w"))
    assert state.counts == ("n", "w")
    assert state.at._fields == ("ring",) and state.at.ring == 0
    for _ in range(5):
        n, w = (int(v) for v in rng.integers(1, 20, 2))
        sizes = [n * w, w, 1, 2 * w]
        concrete = state.resolve(n=n, w=w)
        assert list(concrete.sizes().values()) == sizes
        expected = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        assert concrete.offset("ring", "sum", "position", "tail") == tuple(int(e) for e in expected)
        np.testing.assert_array_equal(state.bases(n=n, w=w), expected[1:])
        assert state.size_of("ring", n=n, w=w) == n * w
    with pytest.raises(ValueError, match="field 'ring' is sized by n\\*w; give the count 'w'"):
        state.resolve(n=3)
    with pytest.raises(ValueError, match="'sum' follows a variable-size field"):
        state.offset("sum")


def test_the_header_record_is_packed_into_the_kernel_parameters_and_read_by_name():
    state = Fields("MA state", ("ring", ("n", "w")), ("sum", "w"), ("position", 1))
    params = Fields("MA params", ("n", 1), ("x", state.header()))
    assert params.size == 3 and params.at.x.sum == 1 and params.at.x.position == 2
    p = params.pack(n=4.0, x=state.bases(n=4, w=3))
    np.testing.assert_array_equal(p, [4.0, 12.0, 15.0])


@pytest.mark.parametrize("bad", ["w*", "1w", ("n", 2.5), ("n", True), ()])
def test_bad_count_expressions_are_refused(bad):
    with pytest.raises(ValueError, match="size of field 'a' must be"):
        Fields("bad", ("a", bad))


class PerChannel(Block):
    STATE = Fields("PerChannel state", ("ring", ("n", "w")), ("sum", "w"))
    OUT = Fields("PerChannel outputs", ("y", "w"), ("flag", 1))

    def __init__(self, n, w=None):
        super().__init__()
        self.n = n
        self.declare_input("u", w)
        self.OUT.declare_outputs(self, dims={"w": w} if w else None)

    def configure(self, dt):
        w = self.output_width("y")
        self.STATE.declare_states(self, dims={"n": self.n, "w": w}, ring=0.0, sum=np.arange(w, dtype=float))


def test_declaring_count_sized_fields():
    b = PerChannel(4)
    assert [(n, p.width) for n, p in b.outputs.items()] == [("y", None), ("flag", 1)]
    b.outputs["y"].width = 3
    b.configure(1e-3)
    assert [(n, v.size) for n, v in b.states.items()] == [("ring", 12), ("sum", 3)]
    PerChannel.STATE.check(b, "state", dims={"n": 4, "w": 3})
    with pytest.raises(ValueError, match="state 'ring' has 12 values but the kernel layout .* gives it 15"):
        PerChannel.STATE.check(b, "state", dims={"n": 5, "w": 3})
    assert PerChannel(2, w=5).outputs["y"].width == 5


_NAMED = Fields("named", ("a", 3), ("b", 2), ("rec", Fields("rec", ("c", 1), ("d", 2)))).at
_A, _B, _D = 0, 3, 6


def test_kernels_read_named_offsets_as_constants():
    from numba import njit

    @njit
    def named(x):
        return x[_NAMED.a + 2] * x[_NAMED.b + 1] + x[_NAMED.rec.d + 1]

    @njit
    def literal(x):
        return x[_A + 2] * x[_B + 1] + x[_D + 1]

    x = np.arange(1.0, 9.0)
    assert named(x) == literal(x) == 3.0 * 5.0 + 8.0


# -- no kernel module keeps a hand-written offset table --------------------------------------

import ast  # noqa: E402
import re  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
KERNEL_MODULES = sorted({*ROOT.glob("blocks/**/*.py"), *ROOT.glob("plants/**/*.py")})

# Module-level integer constants that are not offsets into x, u, p or y, with the reason.
NOT_OFFSETS = {
    ("blocks/checks.py", "MAX_WIDTH"): "the widest port allowed, a limit",
    ("blocks/estimation.py", "JACOBI_MAX_SWEEPS"): "the Jacobi eigensolver's sweep cap, a limit",
    ("blocks/checks.py", "_SHOWN"): "how many values a message prints",
    ("blocks/filters.py", "MAX_TAPS"): "the longest moving average, a limit",
    ("blocks/delay.py", "MAX_DELAY"): "a limit on the delay",
    ("blocks/function.py", "MAX_INPUT_PORTS"): "a limit on input ports",
    ("blocks/switch.py", "MAX_INPUTS"): "a limit on inputs",
    ("blocks/noise.py", "_GOLDEN"): "a hash constant of the noise generator",
    ("blocks/noise.py", "_MIX1"): "a hash constant of the noise generator",
    ("blocks/noise.py", "_MIX2"): "a hash constant of the noise generator",
    ("blocks/noise.py", "SEED_LIMIT"): "the largest seed",
    ("blocks/paper/hybrid.py", "APPROACH"): "a mode code of the hybrid controller",
    ("blocks/paper/hybrid.py", "FORCE_CONTROL"): "a mode code of the hybrid controller",
    ("blocks/paper/hybrid.py", "RETRACT"): "a mode code of the hybrid controller",
    ("blocks/estimation.py", "RLS_UPDATED"): "a return flag of rls_update",
    ("blocks/estimation.py", "RLS_SKIPPED_NONFINITE"): "a return flag of rls_update",
    ("blocks/estimation.py", "RLS_OVERFLOW"): "a return flag of rls_update",
    ("blocks/estimation.py", "RLS_CHECK_EVERY"): "a number of updates",
    ("blocks/estimation.py", "RLS_REPAIRS"): "a number of repairs",
    ("blocks/ode.py", "NON_FINITE"): "an ODEError code",
    ("blocks/ode.py", "RHS_WIDTH"): "an ODEError code",
    ("blocks/ode.py", "OUTPUT_WIDTH"): "an ODEError code",
    ("blocks/ode.py", "_GUARD"): "the number of guard values after an ODE's state, checked under compile(check=True)",
    ("blocks/ode.py", "_MAX_SUBSTEPS"): "a limit on sub-steps",
    ("blocks/paper/paths.py", "TABLE_CELLS"): "cells per loop of the arc-length table (its size is in the header)",
    ("blocks/paper/scan_estimation.py", "HIGHPASS_ORDER"): "the order of the Butterworth high-pass, not an offset",
    ("plants/cleft.py", "CHUNK"): "vertices per bounding chunk of a cleft (stored in its header)",
    ("plants/contact.py", "KELVIN_VOIGT"): "a contact-law code",
    ("plants/contact.py", "HUNT_CROSSLEY"): "a contact-law code",
    ("plants/sensor.py", "_GOLDEN"): "a hash constant of the noise generator",
    ("plants/sensor.py", "_MIX1"): "a hash constant of the noise generator",
    ("plants/sensor.py", "_MIX2"): "a hash constant of the noise generator",
}


def _int_literal(node) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        node = node.operand
    if isinstance(node, ast.BinOp):
        return _int_literal(node.left) and _int_literal(node.right)
    return isinstance(node, ast.Constant) and type(node.value) is int


def _constant_names(target) -> list[str]:
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, ast.Tuple):
        return [n for elt in target.elts for n in _constant_names(elt)]
    return []


KERNEL_ARRAYS = {"x", "u", "p", "y"}
LAYOUT_COMMENT = re.compile(r"^\s*#\s*[xupy]\s*=\s*\[", re.MULTILINE)

# Files another engineer is converting to named fields right now (issue 23 item 1): scanned, their
# findings reported by test_pending_files_are_still_pending, not failed. Remove a file once converted.
PENDING: set[str] = set()


def _literal_stride(index) -> bool:
    for sub in ast.walk(index):
        if isinstance(sub, ast.BinOp) and isinstance(sub.op, ast.Mult):
            for side in (sub.left, sub.right):
                if isinstance(side, ast.Constant) and type(side.value) is int and side.value > 1:
                    return True
    return False


def hand_written_offsets(path: Path, root: Path = ROOT) -> list[str]:
    """Hand-kept layout in a kernel module, as 'file:line what':

    - module-level assignments of range(...) or integer literals to UPPER_CASE names (not in NOT_OFFSETS);
    - module-level assignments from ``Fields.offset(...)`` (hand-unpacked offsets: kernels read ``.at``);
    - layout comments (``# p = [...]``);
    - literal strides: an int literal > 1 multiplied inside an index of a kernel array x, u, p or y.
    """
    found = []
    rel = path.relative_to(root).as_posix()
    text = path.read_text()
    tree = ast.parse(text)
    for node in tree.body:
        if not isinstance(node, ast.Assign):
            continue
        names = [n for t in node.targets for n in _constant_names(t)]
        value = node.value
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Attribute) and value.func.attr == "offset":
            found += [f"{rel}:{node.lineno} {n} = ....offset(...)" for n in names]
            continue
        upper = [n for n in names if n.lstrip("_").isupper()]
        if not upper:
            continue
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id == "range":
            found += [f"{rel}:{node.lineno} {n} = range(...)" for n in upper]
            continue
        values = value.elts if isinstance(value, ast.Tuple) else [value]
        if values and all(_int_literal(v) for v in values):
            found += [f"{rel}:{node.lineno} {n}" for n in upper if (rel, n) not in NOT_OFFSETS]
    for match in LAYOUT_COMMENT.finditer(text):
        found.append(f"{rel}:{text.count(chr(10), 0, match.start()) + 1} layout comment")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in KERNEL_ARRAYS
                and _literal_stride(node.slice)):
            found.append(f"{rel}:{node.lineno} literal stride in {ast.unparse(node)}")
    return found


def test_no_kernel_module_keeps_a_hand_written_offset_table():
    found = [hit for path in KERNEL_MODULES if _rel(path) not in PENDING for hit in hand_written_offsets(path)]
    assert not found, "offsets typed by hand instead of generated by blocks.layout.Fields:\n" + "\n".join(found)
    for path in KERNEL_MODULES:
        assert "_STATE_SIZE =" not in path.read_text(), path


def test_pending_files_are_still_pending():
    """A pending file with nothing left to convert leaves PENDING (so the list only shrinks)."""
    done = [rel for rel in sorted(PENDING) if (ROOT / rel).exists() and not hand_written_offsets(ROOT / rel)]
    assert not done, f"converted, remove from PENDING: {done}"


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_the_exceptions_still_exist():
    for (rel, name), reason in NOT_OFFSETS.items():
        tree = ast.parse((ROOT / rel).read_text())
        names = {n for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
                 for n in _constant_names(t)}
        assert name in names, f"{rel} no longer defines {name} ({reason}): drop it from NOT_OFFSETS"


def test_the_grep_finds_the_tables_it_is_meant_to_forbid(tmp_path):
    bad = tmp_path / "blocks" / "bad.py"
    bad.parent.mkdir()
    bad.write_text("(H_A, H_B, H_SIZE) = range(3)\n_Y_P, _Y_Q = 0, 3\n_STATE_SIZE = 443\nX_RING = 8\n"
                   "_A, _B = Fields('x', ('a', 1), ('b', 1)).offset('a', 'b')\nTOL = 1e-9\n"
                   "_OK = Fields('x', ('a', 1)).at\n# p = [n, 1 / n]\n"
                   "def kernel(k, x, u, p, y):\n    y[0] = p[3 * w + c] + x[w * 7] + A[3 * i + j] + p[_OK.a + 1]\n")
    found = hand_written_offsets(bad, tmp_path)
    assert [f.split(" ", 1)[1] for f in found] == [
        "H_A = range(...)", "H_B = range(...)", "H_SIZE = range(...)", "_Y_P", "_Y_Q", "_STATE_SIZE", "X_RING",
        "_A = ....offset(...)", "_B = ....offset(...)", "layout comment", "literal stride in p[3 * w + c]",
        "literal stride in x[w * 7]"]
