"""SIGTERM takes the Ctrl-C path, and no worker outlives its parent."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from palpate.diagrams.exploration.summary import load_summary

BIN = Path(sys.executable).parent
pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")


def _processes() -> dict[int, tuple[int, int]]:
    """``{pid: (parent pid, process group)}`` of every process, from /proc."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            if fields[0] != "Z":
                found[int(entry.name)] = (int(fields[1]), int(fields[2]))
    return found


def _children(pid: int) -> list[int]:
    return [p for p, (parent, _) in _processes().items() if parent == pid]


def _group(pgid: int) -> list[int]:
    return [p for p, (_, group) in _processes().items() if group == pgid]


def _wait_for(condition, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def test_sigterm_to_reproduce_writes_the_summary_and_leaves_no_process(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([str(BIN / "palpate"), "reproduce", "--quick", "--only", "shape", "--workers", "2",
                             "--no-progress", "--out", str(out)], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: len(_children(proc.pid)) >= 2, 120, "the reproduce run to start its workers")
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, err
    assert "terminated" in err
    summary = load_summary(out / "summary.json")
    assert summary["meta"]["experiments"]["shape"]["status"] == "interrupted"
    _wait_for(lambda: not _group(proc.pid), 15, f"every process of the group to end (left: {_group(proc.pid)})")


WORKER_PARENT = textwrap.dedent("""
    import time
    from palpate.diagrams.sweep import LocalProcesses

    if __name__ == "__main__":
        pool = LocalProcesses(2)._executor()
        futures = [pool.submit(time.sleep, 120) for _ in range(2)]
        while len(pool._processes) < 2 or not all(p.pid for p in pool._processes.values()):
            time.sleep(0.1)
        time.sleep(1.0)
        print(" ".join(str(p.pid) for p in pool._processes.values()), flush=True)
        time.sleep(600)
""")


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(WORKER_PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        workers = [int(pid) for pid in parent.stdout.readline().split()]
        assert len(workers) == 2 and all(pid in _processes() for pid in workers)
        parent.kill()
        parent.wait(timeout=10)
        _wait_for(lambda: not any(pid in _processes() for pid in workers), 10,
                  "the orphaned workers to exit")
    finally:
        if parent.poll() is None:
            parent.kill()
        try:
            os.killpg(parent.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
