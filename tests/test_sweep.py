"""Parameter sweeps: grids, ordering, errors, Ctrl-C, and the same values on every backend."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from palpate.diagrams.sweep import (
    DaskCluster,
    InProcess,
    LocalProcesses,
    SweepError,
    grid,
    points,
    run_sweep,
    seeds_from,
)


def noisy_study(gain, offset=0.0, seed=0):
    """A seeded study: its value depends on its arguments only."""
    rng = np.random.default_rng(seed)
    return {"mean": float(gain * rng.normal() + offset), "draws": rng.normal(size=4) * gain}


def tracking_study(kp, seed=0):
    """A compiled diagram (the demo's PID loop) with a seeded reference amplitude."""
    from palpate.diagrams.demo import tracking_diagram

    amplitude = 0.005 + 0.01 * np.random.default_rng(seed).random()
    d = tracking_diagram()
    d.blocks["ref"].params["amplitude"][...] = amplitude
    sim = d.compile(log=["plant.y", "ref.y"], progress=False)
    sim.set_param("pid.kp", kp)
    res = sim.run(duration=0.5)
    return {"amplitude": amplitude, "max_error": float(np.max(np.abs(res["plant.y"] - res["ref.y"]))),
            "y": res["plant.y"][::50, 0]}


def failing_study(x, seed=0):
    if x == 2:
        raise ValueError(f"x = {x} is not allowed")
    return x * 10 + seed


SLOW_S = 30.0


def slow_study(seed=0):
    """Say that this worker runs a point (a file named by its pid in $SWEEP_TEST_MARKS), then take SLOW_S."""
    marks = os.environ.get("SWEEP_TEST_MARKS")
    if marks:
        with open(os.path.join(marks, str(os.getpid())), "w"):
            pass
    time.sleep(SLOW_S)
    return seed


def assert_same(a, b):
    assert len(a) == len(b)
    for va, vb in zip(a, b):
        assert va.keys() == vb.keys()
        for k in va:
            np.testing.assert_array_equal(va[k], vb[k])


def test_grid_is_the_cartesian_product_last_axis_fastest():
    assert grid(eps=[1, 2], step_min=[0.5, 1.0]) == [
        {"eps": 1, "step_min": 0.5}, {"eps": 1, "step_min": 1.0},
        {"eps": 2, "step_min": 0.5}, {"eps": 2, "step_min": 1.0}]
    assert grid() == [{}]
    assert grid(pattern="raster") == [{"pattern": "raster"}]
    with pytest.raises(ValueError, match="axis 'friction' has no values"):
        grid(friction=[])


def test_points_pair_every_parameter_point_with_every_seed():
    pts = points(grid(friction=[0.1, 0.3]), seeds_from(7, 3))
    assert [(p.index, p.params["friction"], p.seed) for p in pts] == [
        (0, 0.1, 7), (1, 0.1, 8), (2, 0.1, 9), (3, 0.3, 7), (4, 0.3, 8), (5, 0.3, 9)]
    with pytest.raises(ValueError):
        seeds_from(0, 0)


def test_local_processes_give_the_in_process_values_in_point_order():
    g = grid(gain=[1.0, 2.0, 3.0], offset=[0.0, 1.0])
    serial = run_sweep(noisy_study, g, seeds=[0, 1], workers=1)
    local = run_sweep(noisy_study, g, seeds=[0, 1], workers=2)
    assert serial.backend == "in-process" and local.backend == "local processes (2)"
    assert_same(serial.values, local.values)
    assert [(r["gain"], r["offset"], r["seed"]) for r in local.table()][:3] == [(1.0, 0.0, 0), (1.0, 0.0, 1), (1.0, 1.0, 0)]


def test_a_local_dask_cluster_gives_the_same_values_as_local_processes():
    distributed = pytest.importorskip("distributed")
    g = grid(kp=[150.0, 200.0])
    with LocalProcesses(2) as backend:
        local = run_sweep(tracking_study, g, seeds=[0, 1], backend=backend)
        noisy_local = run_sweep(noisy_study, grid(gain=[1.0, 2.0]), seeds=[5, 6], backend=backend)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        on_dask = run_sweep(tracking_study, g, seeds=[0, 1], scheduler=client)
        noisy_dask = run_sweep(noisy_study, grid(gain=[1.0, 2.0]), seeds=[5, 6], scheduler=cluster.scheduler_address)
    assert on_dask.backend.startswith("dask (")
    assert_same(local.values, on_dask.values)
    assert_same(noisy_local.values, noisy_dask.values)
    assert local.values[0]["max_error"] < 0.01  # the loop tracks: the study did run the diagram


def test_a_failed_point_is_named_or_recorded():
    with pytest.raises(SweepError, match=r"failing_study failed at \{'x': 2\} seed 0 \(1 of 3 points failed\): "
                                         r"ValueError: x = 2 is not allowed"):
        run_sweep(failing_study, grid(x=[1, 2, 3]), workers=1)
    res = run_sweep(failing_study, grid(x=[1, 2, 3]), seeds=[1], workers=2, on_error="record")
    assert res.values == [11, None, 31]
    assert [o.point.params["x"] for o in res.errors] == [2]
    assert res.table()[1]["error"] == "ValueError: x = 2 is not allowed"


def _running(pid: int) -> bool:
    """Whether the OS still runs ``pid`` (a zombie or a vanished pid is not running).

    Asked of the OS, not of ``Process.is_alive()``: once another part of the process
    (an asyncio child watcher left by a Dask test) has reaped the child, is_alive()
    gets ECHILD from waitpid and reports a dead worker as alive forever.
    """
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True


def test_ctrl_c_terminates_the_local_workers(tmp_path, monkeypatch):
    monkeypatch.setenv("SWEEP_TEST_MARKS", str(tmp_path))
    backend = LocalProcesses(2)
    workers = []
    both_running = threading.Event()

    def press_ctrl_c():  # once both workers have started a (30 s) point, however long they took to start
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            pids = [int(p.name) for p in tmp_path.iterdir()]
            if len(pids) == 2:
                workers.extend(pids)
                both_running.set()
                break
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    watcher = threading.Thread(target=press_ctrl_c, daemon=True)
    watcher.start()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(slow_study, None, seeds=[0, 1, 2], backend=backend)
    watcher.join(timeout=5)
    assert both_running.is_set(), "the two workers never both started a point"
    deadline = time.monotonic() + 10  # killed workers exit at once; one left running would sleep on
    while any(_running(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(workers) == 2 and not any(_running(pid) for pid in workers)
    assert backend._pool is None  # a new pool is made on next use
    monkeypatch.delenv("SWEEP_TEST_MARKS")
    assert run_sweep(failing_study, grid(x=[3]), seeds=[0, 1], backend=backend).values == [30, 31]
    backend.close()


def test_backend_choices_and_bad_addresses():
    with InProcess() as b:
        assert run_sweep(failing_study, grid(x=[1]), seeds=[2], backend=b).values == [12]
    with pytest.raises(SweepError, match="looks like tcp://host:8786, got 'localhost:8786'"):
        DaskCluster("localhost:8786")
    pytest.importorskip("distributed")
    with pytest.raises(SweepError, match=r"^cannot connect to the Dask scheduler at tcp://127.0.0.1:1: "):
        DaskCluster("tcp://127.0.0.1:1", timeout=1.0)
    with pytest.raises(ValueError, match="workers must be at least 1"):
        LocalProcesses(0)
    with pytest.raises(ValueError, match="on_error"):
        run_sweep(failing_study, grid(x=[1]), on_error="ignore")


def test_an_unreachable_scheduler_gives_its_message_and_no_traceback_at_exit():
    import subprocess
    import sys

    pytest.importorskip("distributed")
    # an unknown host, and an address where connections hang (no route): both leave a half-built Client
    script = ("from palpate.diagrams.sweep import DaskCluster, SweepError\n"
              "for address in ('tcp://nonexistent.invalid:8786', 'tcp://10.255.255.1:8786'):\n"
              "    try:\n"
              "        DaskCluster(address, timeout=1.0)\n"
              "    except SweepError as exc:\n"
              "        print(exc)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "cannot connect to the Dask scheduler at tcp://nonexistent.invalid:8786" in done.stdout
    assert "cannot connect to the Dask scheduler at tcp://10.255.255.1:8786" in done.stdout
    assert "Traceback" not in done.stderr and "Client.__del__" not in done.stderr, done.stderr
