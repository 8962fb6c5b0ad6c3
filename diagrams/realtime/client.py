"""A plant served over UDP, stepped like a simulator: :class:`UdpPlant`."""

from __future__ import annotations

import json
import socket
import time

import numpy as np

from palpate.blocks import checks

from .frames import CLOSE, DESCRIBE, ERROR, HEADER, MAX_DATAGRAM, RESET, STEP, frame_size

__all__ = ["UdpPlant", "PlantError"]


class PlantError(ConnectionError):
    """A served plant did not answer (after every retry) or refused a frame; the message says which."""


class UdpPlant:
    """A plant served by a :class:`~palpate.diagrams.realtime.server.PlantServer` (or ``palpate serve-plant``).

    ``plant.step(**inputs)`` sends one step frame and returns the exported outputs of that
    frame as a dict of float64 arrays, as ``sim.step`` returns them in-process; inputs not
    given keep their last value (at first, the diagram's initial values). ``plant.reset()``
    resets the served plant and returns the outputs its reply carries. A lost request or
    reply is retried ``retries`` times after ``timeout`` s each (the plant runs a retried
    request once, see :mod:`~palpate.diagrams.realtime.frames`), then :class:`PlantError`;
    so does a server that is gone (``ConnectionRefusedError`` on loopback) at once.

    Args:
        address: (host, port) of the server.
        timeout: seconds to wait for each reply.
        retries: how many times a request is sent again before giving up.

    Attributes: ``inputs``, ``outputs`` ([(name, width), ...] in frame order), ``dt`` (the
    period of one frame, s: the plant's base period times its ticks per frame), ``k`` (step
    frames answered since the last reset), ``retried`` (requests sent again so far).
    """

    def __init__(self, address, timeout: float = 0.05, retries: int = 3):
        try:
            host, port = address
        except (TypeError, ValueError):
            raise ValueError(f"UdpPlant address must be a (host, port) pair, got {address!r}") from None
        self.address = (str(host), checks.integer("UdpPlant port", port, 1, 65535))
        self.timeout = checks.positive("UdpPlant timeout", timeout)
        self.retries = checks.count("UdpPlant retries", retries, minimum=0)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.settimeout(self.timeout)
        self._sock.connect(self.address)
        self._seq = 0
        self._buffer = bytearray(MAX_DATAGRAM)
        self.retried = 0
        self.k = 0
        self.stopped_by = None
        n = self._request(DESCRIBE, "describe")
        try:
            description = json.loads(bytes(self._buffer[HEADER.size:n]).decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise PlantError(f"the server at {self._where} sent a describe reply that is not JSON ({exc})") from exc
        self.description = description
        self.inputs = [(name, int(width)) for name, width in description["inputs"]]
        self.outputs = [(name, int(width)) for name, width in description["outputs"]]
        self.dt = float(description["dt"]) * int(description["ticks_per_frame"])
        self._n_in = sum(w for _, w in self.inputs)
        self._n_out = sum(w for _, w in self.outputs)
        self._frame = bytearray(frame_size(self._n_in))
        self._values = np.frombuffer(self._frame, dtype="<f8", offset=HEADER.size)
        self._values[:] = np.asarray(description["initial"], dtype=np.float64)
        self._slots = {}
        i = 0
        for name, width in self.inputs:
            self._slots[name] = (i, width)
            i += width
        self._out_slices = []
        i = 0
        for name, width in self.outputs:
            self._out_slices.append((name, i, i + width))
            i += width

    @property
    def _where(self) -> str:
        return f"udp://{self.address[0]}:{self.address[1]}"

    def _request(self, command: int, what: str) -> int:
        """Send one request (numbered anew) until its reply comes; the reply's length (in ``_buffer``).

        A step sends the input frame; every other command, the header alone."""
        self._seq += 1
        seq = self._seq
        if command == STEP:
            frame = self._frame
            HEADER.pack_into(frame, 0, command, seq)
        else:
            frame = HEADER.pack(command, seq)
        sock, buffer = self._sock, self._buffer
        for attempt in range(self.retries + 1):
            if attempt:
                self.retried += 1
            try:
                sock.send(frame)
            except ConnectionRefusedError:
                raise self._gone(what) from None
            deadline = time.monotonic() + self.timeout
            while True:
                try:
                    n = sock.recv_into(buffer)
                except TimeoutError:
                    break
                except ConnectionRefusedError:
                    raise self._gone(what) from None
                got_command, got_seq = HEADER.unpack_from(buffer) if n >= HEADER.size else (None, None)
                if got_seq != seq:  # a duplicate, or the late reply to an earlier request
                    if time.monotonic() >= deadline:
                        break
                    continue
                if got_command == ERROR:
                    message = bytes(buffer[HEADER.size:n]).decode("utf-8", "replace")
                    raise PlantError(f"the plant at {self._where} refused {what} frame {seq}: {message}")
                if got_command != command:
                    raise PlantError(f"the plant at {self._where} answered {what} frame {seq} with command "
                                     f"{got_command}, expected {command}")
                return n
        raise PlantError(f"no reply from the plant at {self._where} to {what} frame {seq} after "
                         f"{self.retries + 1} tries of {self.timeout * 1e3:g} ms each: is the server running "
                         "and reachable?")

    def _gone(self, what: str) -> PlantError:
        return PlantError(f"the plant at {self._where} is not there ({what} frame {self._seq}: connection refused, "
                          "nothing listens on that port): has its server stopped?")

    def _outputs(self, n: int) -> dict[str, np.ndarray]:
        expected = frame_size(self._n_out)
        if n != expected:
            raise PlantError(f"the plant at {self._where} replied with {n} bytes, expected {expected} "
                             f"({self._n_out} output values)")
        values = np.frombuffer(self._buffer, dtype="<f8", count=self._n_out, offset=HEADER.size)
        return {name: values[a:b].astype(np.float64) for name, a, b in self._out_slices}

    def set_input(self, name: str, value) -> None:
        """Set input ``name`` for the frames to come (held until set again)."""
        slot = self._slots.get(name)
        if slot is None:
            raise ValueError(f"unknown input {name!r} of the plant at {self._where}; inputs: "
                             f"{[n for n, _ in self.inputs]}")
        start, width = slot
        if type(value) is float and width == 1:
            self._values[start] = value
            return
        array = checks.float_array(f"input {name!r}", value, allow_nan=True)
        if array.size != width:
            raise ValueError(f"input {name!r} must have {width} values, got {checks.show(value)} "
                             f"(shape {array.shape})")
        self._values[start:start + width] = array.ravel()

    def step(self, **inputs) -> dict[str, np.ndarray]:
        """Send the inputs and run one frame of the plant; its exported outputs by name."""
        if inputs:
            for name, value in inputs.items():
                self.set_input(name, value)
        n = self._request(STEP, "step")
        self.k += 1
        return self._outputs(n)

    def reset(self) -> dict[str, np.ndarray]:
        """Reset the served plant to tick 0 (inputs keep their values); the outputs of its reply."""
        n = self._request(RESET, "reset")
        self.k = 0
        return self._outputs(n)

    def close_server(self) -> None:
        """Ask the server to exit (a CLOSE frame)."""
        self._request(CLOSE, "close")

    def close(self) -> None:
        """Close this client's socket (the server keeps serving)."""
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        return f"<UdpPlant {self._where}, {len(self.inputs)} inputs, {len(self.outputs)} outputs>"
