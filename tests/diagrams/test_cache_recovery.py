"""A broken or unwritable compiled-code cache is worked around with a warning, never a traceback."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from palpate.diagrams import cache as palpate_cache

from .test_cache_and_debug import SCRIPT, _reference


def _run(cache, *, expect_warning=None):
    env = dict(os.environ, PALPATE_CACHE_DIR=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-W", "always::UserWarning", "-c", SCRIPT], env=env,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    if expect_warning is None:
        assert "CacheWarning" not in done.stderr, done.stderr
    else:
        assert "CacheWarning" in done.stderr and expect_warning in done.stderr, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(result["z"], _reference(), rtol=1e-12, atol=1e-15)
    return result


def _entries(cache: Path, suffix: str) -> list[Path]:
    found = sorted((cache / "loops" / "__pycache__").glob(f"palpate_loop_*{suffix}"))
    assert found, f"no {suffix} file under {cache}"
    return found


@pytest.mark.parametrize("damage", ["truncated index", "garbage data"])
def test_a_broken_entry_is_dropped_recompiled_and_cached_again(tmp_path, damage):
    cache = tmp_path / "cache"
    _run(cache)
    if damage == "truncated index":
        for index in _entries(cache, ".nbi"):
            index.write_bytes(index.read_bytes()[:20])
    else:
        for data in _entries(cache, ".nbc"):
            data.write_bytes(os.urandom(data.stat().st_size))
    again = _run(cache, expect_warning="dropped a broken compiled-code cache entry")
    assert again["misses"] >= 1
    healed = _run(cache)
    assert healed["hits"] >= 1 and healed["misses"] == 0


def test_a_cache_path_that_is_a_file_falls_back_with_a_warning(tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    _run(blocker, expect_warning=f"the compiled-code cache {blocker} cannot be written")


def test_an_unwritable_cache_falls_back_to_a_writable_one(tmp_path, monkeypatch):
    locked = tmp_path / "locked"
    real = palpate_cache.tempfile.NamedTemporaryFile

    def refuse_locked(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).is_relative_to(locked):
            raise PermissionError(13, "Permission denied")
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(palpate_cache.tempfile, "NamedTemporaryFile", refuse_locked)
    monkeypatch.setenv("PALPATE_CACHE_DIR", str(locked))
    monkeypatch.setattr(palpate_cache, "_warned", set())
    with pytest.warns(palpate_cache.CacheWarning, match=r"cannot be written \(Permission denied\); using "):
        where = palpate_cache.cache_dir()
    assert not where.is_relative_to(locked)
    assert palpate_cache._unwritable(where) is None


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_cache_folder_falls_back(tmp_path):
    locked = tmp_path / "ro"
    (locked / "loops").mkdir(parents=True)
    locked.chmod(0o500)
    (locked / "loops").chmod(0o500)
    try:
        _run(locked, expect_warning="cannot be written")
    finally:
        (locked / "loops").chmod(0o700)
        locked.chmod(0o700)


def test_the_generated_source_holds_no_user_text(tmp_path, monkeypatch):
    """A kernel's name reaches the loop's source only as generated identifiers (issue 19, item 6)."""
    from numba import njit

    from palpate.blocks import Constant
    from palpate.diagrams import Diagram

    from ..kernel_blocks import KernelBlock

    marker = tmp_path / "pwned"

    @njit
    def evil_output(k, x, u, p, y):
        y[0] = 2.0 * u[0]

    evil_output.py_func.__qualname__ = f"x\nopen({str(marker)!r}, 'w').close()\n#"
    evil_output.py_func.__name__ = "y\n__import__('os')._exit(3)"

    class Doubler(KernelBlock):
        output = staticmethod(evil_output)

    monkeypatch.setenv("PALPATE_CACHE_DIR", str(tmp_path / "cache"))
    d = Diagram(dt=1.0)
    d.add("c", Constant(1.5))
    d.add("evil", Doubler())
    d.connect("c.y", "evil.u")
    res = d.compile().run(steps=3)
    np.testing.assert_array_equal(res["evil.y"][:, 0], [3.0, 3.0, 3.0])
    assert not marker.exists()
    for source in (tmp_path / "cache" / "loops").glob("palpate_loop_*.py"):
        text = source.read_text()
        assert "open(" not in text and "_exit" not in text
        for line in text.splitlines():
            if line.startswith("#"):
                assert all(ch.isalnum() or ch in " #_.:;|()-,=" for ch in line), line
