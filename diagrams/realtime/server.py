"""A compiled diagram served over UDP from a child process: :class:`PlantServer`.

The child compiles the diagram, binds a UDP socket and answers request frames
(:mod:`palpate.diagrams.realtime.frames`) one at a time until it gets a CLOSE
frame, its parent closes it, or its parent dies: a watchdog thread checks the
parent every :data:`WATCHDOG_PERIOD_S` and the child exits when it is gone, so
a parent killed outright leaves no server behind. The child ignores Ctrl-C
(the parent's runner stops on it and closes the server).

The diagram goes to the child pickled (a ``spawn`` process: it imports palpate
afresh, so every block's class must be importable, and a block built from a
function needs a module-level function, not a lambda).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import socket
import threading
import time
import traceback

from palpate.blocks import checks

from ..errors import DiagramError
from ..sweep import _exit_when_orphaned
from .frames import CLOSE, HEADER, MAX_DATAGRAM, REPLIES, FramedPlant
from .runner import _raise_priority

__all__ = ["PlantServer", "WATCHDOG_PERIOD_S", "serve"]

WATCHDOG_PERIOD_S = 0.25
"""How often a served plant checks that its parent is alive, s."""
_CLOSE_WAIT_S = 5.0


def serve(diagram, host: str = "127.0.0.1", port: int = 0, ticks_per_frame: int = 1, reply: str = "tick",
          ready=None, compile_options: dict | None = None, realtime: bool = True) -> None:
    """Compile ``diagram`` and answer its frames on ``(host, port)`` until a CLOSE frame (blocking).

    ready: called once with ``(address, description)`` when the socket is bound (the
    :class:`PlantServer` child sends them to its parent); by default the address is printed.
    compile_options: keyword arguments of ``Diagram.compile`` (default ``log=[]``, no progress bar).
    realtime: ask for real-time scheduling while serving, best effort (``description["priority"]``
    says what was obtained).
    """
    options = {"log": [], "progress": False, **(compile_options or {})}
    sim = diagram.compile(**options)
    plant = FramedPlant(sim, ticks_per_frame, reply)
    description = plant.describe()
    description["priority"] = _raise_priority()[0] if realtime else "unchanged"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, port))
        sock.settimeout(WATCHDOG_PERIOD_S)
        address = sock.getsockname()
        if ready is None:
            print(f"serving {len(plant.inputs)} inputs, {len(plant.outputs)} outputs on udp://{address[0]}:{address[1]}",
                  flush=True)
        else:
            ready(address, description)
        buffer = bytearray(MAX_DATAGRAM)
        view = memoryview(buffer)
        while True:
            try:
                n, client = sock.recvfrom_into(buffer)
            except TimeoutError:
                continue
            except ConnectionResetError:  # an ICMP error from an earlier reply on some systems
                continue
            data = bytes(view[:n])
            answer = plant.handle(data, client)
            if answer is not None:
                try:
                    sock.sendto(answer, client)
                except OSError:
                    pass
            if n >= HEADER.size and data[0] == CLOSE:
                return


def _child(payload: bytes, host: str, port: int, ticks_per_frame: int, reply: str, parent: int, conn,
           compile_options, realtime) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["TQDM_DISABLE"] = "1"
    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent, WATCHDOG_PERIOD_S), daemon=True,
                     name="palpate-plant-watchdog").start()
    try:
        diagram = pickle.loads(payload)
        serve(diagram, host, port, ticks_per_frame, reply,
              ready=lambda address, description: conn.send(("ready", address, description)),
              compile_options=compile_options, realtime=realtime)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises it
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        except OSError:
            pass
        raise SystemExit(1) from None


class PlantServer:
    """A compiled diagram in a child process, serving its exported ports over UDP.

    ``with PlantServer(diagram, ticks_per_frame=5) as server: UdpPlant(server.address)``.
    The frame format is in :mod:`palpate.diagrams.realtime.frames`; each step frame runs
    ``ticks_per_frame`` base ticks of the diagram with the frame's inputs held.

    Args:
        diagram: a top-level :class:`~palpate.diagrams.Diagram` (with ``dt``) with exported
            inputs and outputs.
        host: the address to bind, default the loopback ``"127.0.0.1"``.
        port: the UDP port, default 0 (any free port; ``address`` says which).
        ticks_per_frame: base ticks per step frame, an integer >= 1 (5 serves a 5 kHz plant to
            a 1 kHz controller).
        reply: which outputs a step's reply carries, ``"tick"`` (those of the frame's first tick,
            as ``sim.step`` returns them) or ``"after"`` (those after the frame); see
            :mod:`~palpate.diagrams.realtime.frames`.
        start_timeout: seconds to wait for the child to compile and bind (a cold numba
            compile of a large diagram takes a minute on a busy machine).
        compile_options: keyword arguments of ``Diagram.compile`` in the child.
        realtime: the child asks for real-time scheduling, best effort (``priority`` says
            what it got).

    Attributes: ``address`` (host, port), ``inputs`` and ``outputs`` ([(name, width), ...] in
    frame order), ``dt`` (the diagram's base period, s), ``pid`` (the child's process id),
    ``priority`` (the child's scheduling, as the runner's report words it).
    """

    def __init__(self, diagram, host: str = "127.0.0.1", port: int = 0, ticks_per_frame: int = 1, *,
                 reply: str = "tick", start_timeout: float = 300.0, compile_options: dict | None = None,
                 realtime: bool = True):
        from ..diagram import Diagram

        if not isinstance(diagram, Diagram):
            raise DiagramError(f"PlantServer diagram must be a palpate Diagram, got {type(diagram).__name__}")
        if diagram.dt is None:
            raise DiagramError("PlantServer diagram must be a top-level Diagram with a base period dt, got dt=None")
        self.ticks_per_frame = checks.count("PlantServer ticks_per_frame", ticks_per_frame)
        self.reply = checks.one_of("PlantServer reply", reply, REPLIES)
        port = checks.integer("PlantServer port", port, 0, 65535)
        if not isinstance(host, str) or not host:
            raise ValueError(f"PlantServer host must be an address string such as '127.0.0.1', got {host!r}")
        start_timeout = checks.positive("PlantServer start_timeout", start_timeout)
        try:
            payload = pickle.dumps(diagram)
        except Exception as exc:
            raise DiagramError(f"PlantServer: the diagram cannot be pickled for the child process "
                               f"({type(exc).__name__}: {exc}); build its blocks from importable classes and "
                               "module-level functions") from exc
        context = multiprocessing.get_context("spawn")
        parent_end, child_end = context.Pipe(duplex=False)
        self._process = context.Process(
            target=_child, name="palpate-plant-server", daemon=True,
            args=(payload, host, port, self.ticks_per_frame, self.reply, os.getpid(), child_end, compile_options,
                  bool(realtime)))
        self._process.start()
        child_end.close()
        self._closed = False
        try:
            message = self._wait_ready(parent_end, start_timeout)
        except BaseException:
            self._stop()
            raise
        finally:
            parent_end.close()
        _, address, description = message
        self.address = (address[0], int(address[1]))
        self.inputs = [(name, int(width)) for name, width in description["inputs"]]
        self.outputs = [(name, int(width)) for name, width in description["outputs"]]
        self.dt = float(description["dt"])
        self.priority = description["priority"]
        self.description = description

    def _wait_ready(self, conn, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            if conn.poll(0.1):
                try:
                    message = conn.recv()
                except EOFError:
                    message = None
                if message is not None and message[0] == "ready":
                    return message
                if message is not None:
                    raise DiagramError(f"PlantServer: the child failed to serve the diagram: {message[1]}\n"
                                       f"{message[2]}")
            if not self._process.is_alive():
                raise DiagramError(f"PlantServer: the child process exited (code {self._process.exitcode}) "
                                   "before serving the diagram")
            if time.monotonic() > deadline:
                raise TimeoutError(f"PlantServer: the child did not compile and bind within {timeout:g} s "
                                   "(raise start_timeout for a large diagram on a busy machine)")

    @property
    def pid(self) -> int:
        return self._process.pid

    def is_alive(self) -> bool:
        """True while the child serves."""
        return self._process.is_alive()

    def close(self) -> None:
        """Send the child a CLOSE frame and wait for it to exit (then terminate it, at worst kill it)."""
        if self._closed:
            return
        self._closed = True
        if self._process.is_alive():
            try:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                    sock.settimeout(0.2)
                    for _ in range(3):
                        sock.sendto(HEADER.pack(CLOSE, 2**64 - 1), self.address)
                        try:
                            sock.recv(64)
                            break
                        except (TimeoutError, ConnectionError):
                            continue
            except OSError:
                pass
        self._stop()

    def _stop(self) -> None:
        self._closed = True
        process = self._process
        process.join(_CLOSE_WAIT_S)
        if process.is_alive():
            process.terminate()
            process.join(_CLOSE_WAIT_S)
        if process.is_alive():
            process.kill()
            process.join(_CLOSE_WAIT_S)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            if not self._closed:
                self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"udp://{self.address[0]}:{self.address[1]}"
        return f"<PlantServer {state}, {len(self.inputs)} inputs, {len(self.outputs)} outputs>"
