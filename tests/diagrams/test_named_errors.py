"""Every raw error of the engine is a named one (issue 24 items 7 and 9, issue 25 item 6).

A diagram nested in itself, a bad exported width, a block too large for the
memory or the schedule table, a kernel numba cannot type, a full disk under
the cache, a broken generated-loop file: each gives a DiagramError naming what
is at fault, or a CacheWarning and a correct run.
"""

import errno
import warnings

import numpy as np
import pytest
from numba import njit

from palpate.blocks import Block, Constant, Gain
from palpate.diagrams import Diagram, DiagramError
from palpate.diagrams import cache, codegen, compiler

from ..kernel_blocks import KernelBlock


def test_a_diagram_cannot_hold_itself_or_a_diagram_that_holds_it():
    outer, inner, innermost = Diagram(dt=0.1, name="outer"), Diagram(name="inner"), Diagram(name="innermost")
    with pytest.raises(DiagramError, match=r"diagram 'outer' cannot hold itself as 'me'"):
        outer.add("me", outer)
    outer.add("inner", inner)
    inner.add("innermost", innermost)
    with pytest.raises(DiagramError, match=r"diagram 'inner' cannot hold a diagram that contains it \('outer'\)"):
        inner.add("outer", outer)
    with pytest.raises(DiagramError, match=r"diagram 'innermost' cannot hold a diagram that contains it"):
        innermost.add("outer", outer)


@pytest.mark.parametrize("width", [-3, 0, 2.5, True, "2", 2**40])
def test_an_exported_width_that_is_not_a_positive_integer_is_named(width):
    d = Diagram(dt=0.1)
    d.add("g", Gain(2.0))
    with pytest.raises(DiagramError, match=r"exported input 'u': width must be an integer from 1 to \d+, got "):
        d.export_input("u", "g.u", width=width)


@njit
def _hold_update(k, x, u, p):
    x[0] = u[0]


class _Buffer(Block):
    update = staticmethod(_hold_update)

    def __init__(self, n, **kw):
        super().__init__(**kw)
        self.declare_input("u", 1)
        self.declare_state("buffer", np.zeros(n))


def test_a_block_whose_state_exceeds_half_the_available_memory_is_refused_by_name(monkeypatch):
    monkeypatch.setattr(compiler, "available_memory", lambda: 64 * 2**20)
    d = Diagram(dt=0.1)
    d.add("c", Constant(1.0))
    d.add("big", _Buffer(5 * 2**20))  # 40 MiB of state
    d.connect("c.y", "big.u")
    with pytest.raises(DiagramError, match=r"block 'big' \(_Buffer\): its state and parameters take 40.0 MiB, more "
                                           r"than 50% of the 64.0 MiB of memory available"):
        d.compile()


def test_a_rate_beyond_the_schedule_table_names_the_block():
    d = Diagram(dt=0.1)
    d.add("c", Constant(1.0))
    d.add("slow", _Buffer(1, rate=2**40))
    d.connect("c.y", "slow.u")
    with pytest.raises(DiagramError, match=r"block 'slow' \(_Buffer\): rate 1099511627776 base ticks is more than "
                                           r"the schedule table holds"):
        d.compile()


@njit
def _mistyped_output(k, x, u, p, y):
    y[0] = u[0] + "volts"


class Mistyped(KernelBlock):
    output = staticmethod(_mistyped_output)


def test_a_kernel_type_error_names_the_block_its_class_and_the_kernel():
    d = Diagram(dt=0.1)
    d.add("c", Constant(1.0))
    d.add("meter", Mistyped())
    d.connect("c.y", "meter.u")
    with pytest.raises(DiagramError) as err:
        d.compile()
    text = str(err.value)
    assert text.startswith("block 'meter' (Mistyped): its output kernel _mistyped_output does not compile with numba:\n")
    assert "add(float64, " in text  # numba's own message follows


def _small(gain):
    d = Diagram(dt=0.1)
    d.add("c", Constant(1.5))
    d.add("g", Gain(gain))
    d.connect("c.y", "g.u")
    return d


def _fresh_process_state(monkeypatch, tmp_path):
    monkeypatch.setenv("PALPATE_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(codegen, "_loaded", {})
    monkeypatch.setattr(cache, "_warned", set())


def test_a_full_disk_under_the_cache_warns_and_runs(monkeypatch, tmp_path):
    _fresh_process_state(monkeypatch, tmp_path)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cache.tempfile, "mkstemp", full)
    with pytest.warns(cache.CacheWarning, match=r"cannot write the generated loop .*No space left on device"):
        res = _small(3.0).compile().run(steps=3)
    np.testing.assert_array_equal(res["g.y"][:, 0], [4.5, 4.5, 4.5])


def test_numba_failing_to_save_for_a_full_disk_warns_and_runs(monkeypatch, tmp_path):
    from numba.core.caching import IndexDataCacheFile

    _fresh_process_state(monkeypatch, tmp_path)

    def full(self, key, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(IndexDataCacheFile, "save", full)
    with pytest.warns(cache.CacheWarning, match=r"cannot write compiled code to .*No space left on device"):
        res = _small(5.0).compile().run(steps=2)
    np.testing.assert_array_equal(res["g.y"][:, 0], [7.5, 7.5])


def test_a_broken_generated_loop_file_is_replaced(monkeypatch, tmp_path):
    _fresh_process_state(monkeypatch, tmp_path)
    np.testing.assert_array_equal(_small(7.0).compile().run(steps=2)["g.y"][:, 0], [10.5, 10.5])
    (source,) = (tmp_path / "cache" / "loops").glob("palpate_loop_*.py")
    source.write_bytes(b"\xff\xfe not a loop \x80\n")
    codegen._loaded.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnicodeWarning)
        np.testing.assert_array_equal(_small(7.0).compile().run(steps=2)["g.y"][:, 0], [10.5, 10.5])
    source.unlink()
    source.mkdir()
    (source / "junk").write_text("x")
    codegen._loaded.clear()
    with pytest.warns(cache.CacheWarning, match=r"is a folder; replacing it"):
        np.testing.assert_array_equal(_small(7.0).compile().run(steps=2)["g.y"][:, 0], [10.5, 10.5])
    assert source.is_file()
