"""Real time and hardware in the loop: the runner's schedule, the UDP frame format, a served plant.

References: the schedule's closed form (deadline i at t0 + i T on an injected fake clock), the
frame layout built by hand with ``struct`` from the module's documented format, and the same
diagram stepped in-process by its own Simulator (bit for bit: the served plant must run the
same arithmetic). Everything runs on the loopback address; every loop is bounded in count and
in time.
"""

import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from palpate.blocks import MovingAverage, StateSpace
from palpate.diagrams import Diagram, DiagramError
from palpate.diagrams.realtime import FramedPlant, OverrunError, PlantError, PlantServer, RealTimeRunner, UdpPlant

MS = 1_000_000  # ns
READ_NS = 100   # the fake clock advances this much at every read


# -- the runner on a fake clock ------------------------------------------------------------------


class FakeTime:
    """A clock in integer ns that advances READ_NS per read; sleep(s) advances it by s plus an oversleep."""

    def __init__(self, oversleep_ns=30_000, start=10**12):
        self.now = start
        self.oversleep = oversleep_ns
        self.sleeps = []          # (asked s, woke at ns)
        self.on_sleep = None

    def clock(self):
        self.now += READ_NS
        return self.now

    def sleep(self, seconds):
        assert 0 < seconds < 10, seconds
        self.now += round(seconds * 1e9) + self.oversleep
        self.sleeps.append((seconds, self.now))
        if self.on_sleep is not None:
            self.on_sleep(len(self.sleeps))


class FakeSim:
    """Steps cost ``cost(k)`` ns of fake time; records when each step started."""

    def __init__(self, fake, cost=lambda k: 100_000, dt=1e-3):
        self.fake, self.cost, self.dt = fake, cost, dt
        self.k = 0
        self.started = []
        self.inputs = []
        self.stopped_by = None

    def step(self, **inputs):
        self.started.append(self.fake.now)
        self.inputs.append(inputs)
        self.fake.now += self.cost(self.k)
        self.k += 1
        return {"y": np.array([float(self.k)])}


def runner(fake, sim, **kw):
    return RealTimeRunner(sim, clock=fake.clock, sleep=fake.sleep, pin=False, realtime=False, **kw)


def test_ticks_start_at_their_deadlines_after_sleeping_then_spinning():
    fake = FakeTime()
    sim = FakeSim(fake)
    written = []
    r = runner(fake, sim, read=lambda: {"u": 1.0}, write=written.append, spin=2e-4)
    t0 = fake.now + READ_NS  # the runner's first clock read
    report = r.run(steps=10)
    deadlines = t0 + np.arange(10) * MS
    started = np.array(sim.started)
    assert report.ticks == 10 and report.missed == 0 and sim.k == 10
    assert np.all(started >= deadlines) and np.all(started - deadlines < 20 * READ_NS)
    np.testing.assert_allclose(report.lateness, (started - deadlines) * 1e-9, rtol=0, atol=1e-12)
    assert report.lateness_max < 20 * READ_NS * 1e-9
    np.testing.assert_array_equal(report.deadlines, np.arange(10))
    # every wait after the first tick slept until about 0.2 ms before the deadline, then spun
    for (asked, woke), deadline in zip(fake.sleeps, deadlines[1:]):
        assert woke - fake.oversleep == pytest.approx(deadline - 200_000, abs=5 * READ_NS)
    assert [w["y"][0] for w in written] == list(range(1, 11))
    assert all(i == {"u": 1.0} for i in sim.inputs)
    assert report.step_p99 == pytest.approx(100_000e-9 + READ_NS * 1e-9, abs=1e-9)


def test_duration_counts_deadlines():
    fake = FakeTime()
    report = runner(fake, FakeSim(fake), period=2e-3).run(duration=0.02)
    assert report.ticks == 10 and report.missed == 0


SLOW_TICK = 2  # this tick takes 3.5 periods: it ends after deadlines 3, 4 and 5


def slow_cost(k):
    return 3_500_000 if k == SLOW_TICK else 100_000


def test_skip_drops_the_missed_deadlines_and_keeps_the_schedule():
    fake = FakeTime()
    sim = FakeSim(fake, slow_cost)
    t0 = fake.now + READ_NS
    report = runner(fake, sim, on_overrun="skip").run(steps=6)
    assert report.ticks == 6 == sim.k and report.missed == 3
    np.testing.assert_array_equal(report.deadlines, [0, 1, 2, 6, 7, 8])
    started = np.array(sim.started)
    assert np.all(started - (t0 + report.deadlines * MS) >= 0)
    assert report.lateness_max < 20 * READ_NS * 1e-9  # the executed ticks were all on time


def test_catch_up_runs_the_missed_ticks_back_to_back():
    fake = FakeTime()
    sim = FakeSim(fake, slow_cost)
    t0 = fake.now + READ_NS
    report = runner(fake, sim, on_overrun="catch_up").run(steps=8)
    assert report.ticks == 8 and report.missed == 3
    np.testing.assert_array_equal(report.deadlines, np.arange(8))
    late_ms = (np.array(sim.started) - (t0 + np.arange(8) * MS)) / MS
    # tick 2 ends at 5.5 ms; ticks 3, 4, 5 follow at once (0.1 ms each), tick 6 is on time again
    np.testing.assert_allclose(late_ms[3:6], [2.5, 1.6, 0.7], atol=0.01)
    assert abs(late_ms[6]) < 0.01 and abs(late_ms[7]) < 0.01


def test_raise_stops_at_the_overrun_with_the_report_so_far():
    fake = FakeTime()
    sim = FakeSim(fake, slow_cost)
    with pytest.raises(OverrunError, match=r"tick 2 \(deadline 2\) ended 3\.5\d* ms after its deadline, past 3") as info:
        runner(fake, sim, on_overrun="raise").run(steps=10)
    assert info.value.report.ticks == 3 and info.value.report.missed == 3 and sim.k == 3


def test_a_block_that_stops_the_simulator_ends_the_run():
    fake = FakeTime()
    sim = FakeSim(fake)
    original = sim.step

    def step(**inputs):
        out = original(**inputs)
        if sim.k == 4:
            sim.stopped_by = "sm"
        return out

    sim.step = step
    report = runner(fake, sim).run(steps=100)
    assert report.ticks == 4 and report.stopped_by == "sm"


def test_ctrl_c_stops_between_ticks_and_returns_the_report():
    fake = FakeTime()
    sim = FakeSim(fake)
    fake.on_sleep = lambda n: os.kill(os.getpid(), signal.SIGINT) if n == 5 else None
    before = signal.getsignal(signal.SIGINT)
    report = runner(fake, sim).run(steps=1000)
    assert report.interrupted and report.ticks == sim.k and 4 <= report.ticks <= 6
    assert signal.getsignal(signal.SIGINT) is before
    assert "interrupted" in report.summary()


def test_keyboard_interrupt_from_read_returns_the_report():
    fake = FakeTime()
    sim = FakeSim(fake)
    calls = []

    def read():
        calls.append(1)
        if len(calls) == 7:
            raise KeyboardInterrupt
        return None

    report = runner(fake, sim, read=read).run(steps=1000)
    assert report.interrupted and report.ticks == 6 == sim.k
    assert report.lateness.shape == report.step_time.shape == (6,)


@pytest.mark.parametrize("kw, match", [
    ({"period": 0.0}, "period must be a positive"),
    ({"on_overrun": "later"}, "on_overrun must be one of 'skip', 'catch_up', 'raise'"),
    ({"read": 3}, "read must be callable"),
    ({"spin": -1.0}, "spin must be a non-negative"),
])
def test_bad_runner_arguments_are_named(kw, match):
    fake = FakeTime()
    with pytest.raises(ValueError, match=match):
        runner(fake, FakeSim(fake), **kw)
    with pytest.raises(ValueError, match="duration or steps, not both"):
        runner(fake, FakeSim(fake)).run(duration=1.0, steps=3)


# -- a plant to serve ----------------------------------------------------------------------------

A = [[0.0, 1.0], [-200.0, -4.0]]


def plant_diagram(feedthrough: bool = False) -> Diagram:
    """An oscillator driven by u (1), a 3-tap average of its position at half rate, a second input d (2)."""
    d = Diagram(dt=1e-3)
    d.add("osc", StateSpace(A, [[0.0], [2.0]], [[1.0, 0.0]], [[0.0]], method="zoh"))
    d.add("avg", MovingAverage(3, rate=2))
    d.add("drift", StateSpace(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)), method="zoh"))
    d.connect("osc.y", "avg.u")
    d.export_input("u", "osc.u", width=1)
    d.export_input("d", "drift.u", width=2)
    d.export_output("y", "osc.y")
    d.export_output("y_slow", "avg.y")
    d.export_output("drift", "drift.y")
    if feedthrough:  # a block of a kind already there, so that no new loop compiles
        d.add("g", MovingAverage(3, rate=2))
        d.export_input("w", "g.u", width=1)
        d.export_output("z", "g.y")
    return d


def inputs_at(j: int):
    return {"u": np.float64(np.sin(0.37 * j)), "d": np.array([np.cos(0.1 * j), 0.5 - 0.01 * j])}


@pytest.fixture(scope="module")
def reference():
    """The plant stepped in-process (one compile, reset by each user)."""
    return plant_diagram().compile(log=[], progress=False)


@pytest.fixture(scope="module")
def served():
    with PlantServer(plant_diagram(), ticks_per_frame=3, realtime=False) as server:
        yield server


def pack(command, seq, values=()):
    return struct.pack(f"<BQ{len(values)}d", command, seq, *values)


def unpack(data):
    n = (len(data) - 9) // 8
    command, seq, *values = struct.unpack(f"<BQ{n}d", data)
    return command, seq, np.array(values)


def in_process_frames(sim, frames: int, ticks: int):
    """Per frame: the outputs of each of its ticks (as sim.step returns them), concatenated y, y_slow, drift."""
    sim.reset()
    out = []
    for j in range(frames):
        ticks_out = [sim.step(**inputs_at(j))]
        ticks_out += [sim.step() for _ in range(ticks - 1)]
        out.append([np.concatenate([t["y"], t["y_slow"], t["drift"]]) for t in ticks_out])
    return out


# -- the frame format (no sockets) ----------------------------------------------------------------


def test_frames_follow_the_documented_layout(reference):
    sim = plant_diagram().compile(log=[], progress=False)
    plant = FramedPlant(sim, ticks_per_frame=2)
    assert plant.inputs == [("u", 1), ("d", 2)] and plant.outputs == [("y", 1), ("y_slow", 1), ("drift", 2)]
    described = plant.handle(pack(3, 1), "a")
    assert struct.unpack_from("<BQ", described) == (3, 1)
    info = json.loads(described[9:].decode())
    assert info["inputs"] == [["u", 1], ["d", 2]] and info["ticks_per_frame"] == 2 and info["dt"] == 1e-3
    assert info["initial"] == [0.0, 0.0, 0.0] and info["reply"] == "tick"
    reset = plant.handle(pack(1, 3), "a")
    assert len(reset) == 9 + 8 * 4 and unpack(reset)[:2] == (1, 3) and np.isnan(unpack(reset)[2]).all()
    expected = in_process_frames(reference, 4, 2)
    for j in range(4):
        i = inputs_at(j)
        request = pack(0, 10 + j, [float(i["u"]), *i["d"]])
        assert len(request) == 9 + 8 * 3
        command, seq, values = unpack(plant.handle(request, "a"))
        assert (command, seq) == (0, 10 + j)
        assert values.tobytes() == expected[j][0].tobytes()  # the frame's first tick, bit for bit
    assert sim.k == 8
    # a repeat of the last request is answered from the cache without running; an older one is dropped
    again = plant.handle(pack(0, 13, [9.0, 9.0, 9.0]), "a")
    assert unpack(again)[2].tobytes() == expected[3][0].tobytes() and sim.k == 8
    assert plant.handle(pack(0, 12, [9.0, 9.0, 9.0]), "a") is None and sim.k == 8
    # a new client address starts its own count
    assert unpack(plant.handle(pack(0, 1, [0.0, 0.0, 0.0]), "b"))[0] == 0 and sim.k == 10
    closed = plant.handle(pack(2, 99), "b")
    assert closed == struct.pack("<BQ", 2, 99)


@pytest.mark.parametrize("frame, match", [
    (b"\x00\x01", "9-byte header"),
    (pack(0, 5, [1.0, 2.0]), r"step frame of this plant is 33 bytes \(9 header \+ 8 x 3 values: u \(1\), d \(2\)\); got 25"),
    (pack(7, 5), "unknown command 7"),
])
def test_bad_frames_get_an_error_reply_that_says_why(frame, match):
    plant = FramedPlant(plant_diagram().compile(log=[], progress=False))
    reply = plant.handle(frame, "a")
    assert reply[0] == 255
    assert re.search(match, reply[9:].decode())


def test_reply_after_carries_the_outputs_of_the_next_tick(reference):
    sim = plant_diagram().compile(log=[], progress=False)
    plant = FramedPlant(sim, ticks_per_frame=3, reply="after")
    expected = in_process_frames(reference, 5, 3)
    _, _, first = unpack(plant.handle(pack(1, 1), "a"))
    assert first.tobytes() == expected[0][0].tobytes()  # reset: the outputs of tick 0
    for j in range(4):
        i = inputs_at(j)
        _, _, values = unpack(plant.handle(pack(0, 2 + j, [float(i["u"]), *i["d"]]), "a"))
        assert values.tobytes() == expected[j + 1][0].tobytes()
        assert sim.k == 3 * (j + 1)
    with pytest.raises(DiagramError, match=r"reply='after' needs .* w -> z"):
        FramedPlant(plant_diagram(feedthrough=True).compile(log=[], progress=False), reply="after")


# -- over UDP ------------------------------------------------------------------------------------


def test_lockstep_over_udp_is_bit_identical_to_the_plant_in_process(served, reference):
    assert served.inputs == [("u", 1), ("d", 2)] and served.address[0] == "127.0.0.1"
    expected = in_process_frames(reference, 40, 3)
    with UdpPlant(served.address, timeout=0.5) as plant:
        assert plant.dt == pytest.approx(3e-3)
        assert np.isnan(plant.reset()["y"]).all()
        for j in range(40):
            out = plant.step(**inputs_at(j))
            got = np.concatenate([out["y"], out["y_slow"], out["drift"]])
            assert got.tobytes() == expected[j][0].tobytes(), j
        assert plant.k == 40 and plant.retried == 0
        # held inputs: a frame without arguments repeats the last values, as sim.step does
        reference.reset()
        plant.reset()
        plant.step(u=0.25, d=[1.0, 2.0])
        reference.step(u=0.25, d=np.array([1.0, 2.0]))
        for _ in range(2):
            reference.step()
        held = plant.step()
        assert held["drift"].tobytes() == reference.step()["drift"].tobytes()
        with pytest.raises(ValueError, match=r"unknown input 'v'.*\['u', 'd'\]"):
            plant.step(v=1.0)
        with pytest.raises(ValueError, match=r"input 'd' must have 2 values"):
            plant.step(d=[1.0, 2.0, 3.0])


class LossyProxy:
    """Forwards datagrams between one client and a server on loopback, dropping, doubling or holding back
    chosen ones (counted per direction from 1); a held datagram goes out after the next one in its direction."""

    def __init__(self, server, drop=(), duplicate=(), hold=(), direction="reply"):
        self.server = server
        self.rules = {"drop": set(drop), "duplicate": set(duplicate), "hold": set(hold)}
        self.direction = direction
        self.count = {"request": 0, "reply": 0}
        self.held = []
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.address = self.sock.getsockname()
        self.client = None
        self.running = True
        self.thread = threading.Thread(target=self._forward, daemon=True)
        self.thread.start()

    def _forward(self):
        deadline = time.monotonic() + 60
        while self.running and time.monotonic() < deadline:
            try:
                data, source = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            way = "reply" if source == self.server else "request"
            if way == "request":
                self.client = source
            target = self.server if way == "request" else self.client
            self.count[way] += 1
            n = self.count[way] if way == self.direction else 0
            if n in self.rules["drop"]:
                continue
            if n in self.rules["hold"]:
                self.held.append((data, target))
                continue
            self.sock.sendto(data, target)
            if n in self.rules["duplicate"]:
                self.sock.sendto(data, target)
            if way == self.direction:
                for late, to in self.held:
                    self.sock.sendto(late, to)
                self.held.clear()

    def close(self):
        self.running = False
        self.thread.join(5)
        self.sock.close()


# datagram 1 each way is the describe, 2 the reset, 3 + j step j: these touch the 6th step (datagram 8)
TROUBLE = {
    "lost request": (dict(drop={8}, direction="request"), 1),
    "lost reply": (dict(drop={8}), 1),
    "duplicated reply": (dict(duplicate={8}), 0),
    "reply held back behind its retry": (dict(hold={8}), 1),
}


@pytest.mark.parametrize("trouble", list(TROUBLE))
def test_lost_duplicated_and_reordered_frames_leave_the_trajectory_exact(served, reference, trouble):
    rules, retries = TROUBLE[trouble]
    expected = in_process_frames(reference, 12, 3)
    proxy = LossyProxy(served.address, **rules)
    try:
        with UdpPlant(proxy.address, timeout=0.2, retries=3) as plant:
            plant.reset()
            for j in range(12):
                out = plant.step(**inputs_at(j))
                got = np.concatenate([out["y"], out["y_slow"], out["drift"]])
                assert got.tobytes() == expected[j][0].tobytes(), j
            assert plant.retried == retries
    finally:
        proxy.close()


def _bounded(call, seconds=20.0):
    """Run ``call`` in a thread; its exception (or None), and whether it finished within ``seconds``."""
    box = {}

    def target():
        try:
            call()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["exc"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    return box.get("exc"), not thread.is_alive()


def test_a_dead_server_gives_a_clear_error_and_no_hang():
    server = PlantServer(plant_diagram(), realtime=False)
    plant = UdpPlant(server.address, timeout=0.05, retries=2)
    plant.step(u=1.0)
    os.kill(server.pid, signal.SIGKILL)
    server._process.join(10)
    exc, finished = _bounded(lambda: plant.step(u=1.0))
    assert finished, "step() hung on a dead server"
    assert isinstance(exc, PlantError)
    assert "udp://127.0.0.1" in str(exc) and ("not there" in str(exc) or "no reply" in str(exc))
    server.close()
    plant.close()
    # nothing ever listened: the client says so at once, without hanging
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()
    exc, finished = _bounded(lambda: UdpPlant(free, timeout=0.05, retries=1))
    assert finished and isinstance(exc, PlantError)


def test_a_silent_peer_times_out_after_its_retries():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        exc, finished = _bounded(lambda: UdpPlant(silent.getsockname(), timeout=0.05, retries=2))
    assert finished and isinstance(exc, PlantError)
    assert "after 3 tries of 50 ms each" in str(exc)


ORPHAN_SCRIPT = textwrap.dedent("""
    import time
    from palpate.blocks import StateSpace
    from palpate.diagrams import Diagram
    from palpate.diagrams.realtime import PlantServer
    if __name__ == "__main__":
        d = Diagram(dt=1e-3)
        d.add("osc", StateSpace({A!r}, [[0.0], [2.0]], [[1.0, 0.0]], [[0.0]], method="zoh"))
        d.export_input("u", "osc.u", width=1)
        d.export_output("y", "osc.y")
        server = PlantServer(d, realtime=False)
        print(server.pid, flush=True)
        time.sleep(120)
""")


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return not any(line.startswith("State:") and ("Z" in line.split()[1] or "X" in line.split()[1])
                           for line in fh)
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_no_orphaned_server_after_its_parent_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(ORPHAN_SCRIPT.format(A=A))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = None
    try:
        line = [None]
        reader = threading.Thread(target=lambda: line.__setitem__(0, parent.stdout.readline()), daemon=True)
        reader.start()
        reader.join(240)
        assert line[0], "the parent script did not start its server"
        child = int(line[0])
        assert _running(child)
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 15
        while _running(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(child), "the served plant outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        if child is not None and _running(child):
            os.kill(child, signal.SIGKILL)


def test_a_compiled_simulator_under_the_real_clock_counts_its_ticks(reference):
    reference.reset()
    report = RealTimeRunner(reference, read=lambda: inputs_at(0), pin=False, realtime=False).run(steps=20)
    assert report.ticks + report.missed >= 20 and reference.k == report.ticks == 20
    assert np.isfinite([report.lateness_p50, report.lateness_p99, report.lateness_max, report.step_p99]).all()
    import matplotlib.pyplot as plt

    fig = report.plot()
    assert len(fig.axes) == 2
    plt.close(fig)


def test_server_arguments_are_checked():
    with pytest.raises(ValueError, match="ticks_per_frame must be an integer >= 1, got 0"):
        PlantServer(plant_diagram(), ticks_per_frame=0)
    with pytest.raises(DiagramError, match="dt=None"):
        PlantServer(Diagram(dt=None))
    with pytest.raises(ValueError, match="reply must be one of 'tick', 'after'"):
        PlantServer(plant_diagram(), reply="before")


def test_palpate_serve_plant_serves_a_saved_diagram(tmp_path, reference):
    path = tmp_path / "plant.toml"
    plant_diagram().save(path)
    server = subprocess.Popen([sys.executable, "-m", "palpate", "serve-plant", str(path), "--ticks-per-frame", "3"],
                              stdout=subprocess.PIPE, text=True)
    try:
        line = [None]
        reader = threading.Thread(target=lambda: line.__setitem__(0, server.stdout.readline()), daemon=True)
        reader.start()
        reader.join(240)
        assert line[0] and line[0].startswith("serving 2 inputs, 3 outputs on udp://127.0.0.1:"), line[0]
        port = int(line[0].rsplit(":", 1)[1])
        expected = in_process_frames(reference, 5, 3)
        with UdpPlant(("127.0.0.1", port), timeout=0.5) as plant:
            plant.reset()
            for j in range(5):
                out = plant.step(**inputs_at(j))
                assert np.concatenate([out["y"], out["y_slow"], out["drift"]]).tobytes() == expected[j][0].tobytes()
            plant.close_server()
        assert server.wait(20) == 0
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(10)


def test_an_overrun_past_the_end_of_the_duration_is_no_miss():
    fake = FakeTime()
    sim = FakeSim(fake, lambda k: 3_500_000 if k == 4 else 100_000)
    report = runner(fake, sim, on_overrun="raise").run(duration=0.005)  # deadlines 0-4; the last tick overruns
    assert report.ticks == 5 and report.missed == 0
    report = runner(fake, FakeSim(fake, lambda k: 3_500_000 if k == 3 else 100_000)).run(duration=0.005)
    assert report.ticks == 4 and report.missed == 1  # deadline 4 dropped, 5 and 6 are past the duration
