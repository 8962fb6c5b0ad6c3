"""The UDP wire format of a served plant, and the plant side of it over a compiled diagram.

Every frame is one UDP datagram, little-endian, with no padding::

    request:  <B command> <Q sequence> [<d value> ...]     9 + 8 n bytes
    reply:    <B command> <Q sequence> [<d value> ...]     the command and sequence echoed

Commands (the first byte):

==========  =====  ===========================================================================
STEP        0      values: the exported inputs, each input's width of float64 in the order of
                   ``diagram.export_input`` (the order :attr:`FramedPlant.inputs` lists).
                   The plant sets them and runs ``ticks_per_frame`` base ticks with them held.
                   Reply values: the exported outputs, in export order (:attr:`FramedPlant.outputs`).
RESET       1      no values. The plant goes back to tick 0 (``Simulator.reset``); inputs keep
                   their values. Reply values: the outputs, as for a step (see ``reply``).
CLOSE       2      no values. The reply has no values; the server then exits.
DESCRIBE    3      no values (an extension for clients that know nothing of the plant). Reply:
                   the header, then UTF-8 JSON ``{"inputs": [[name, width], ...], "outputs":
                   [[name, width], ...], "initial": [inputs' initial values], "dt": base period s,
                   "ticks_per_frame": n, "reply": "tick" or "after"}``.
ERROR       255    reply only: the request was refused or the plant failed; the header echoes
                   the request's sequence number (0 if the frame was too short to have one) and
                   UTF-8 text follows saying why.
==========  =====  ===========================================================================

Which outputs a step's reply carries (``reply``, fixed when the plant is served):

- ``"tick"`` (default): the outputs of the frame's first tick, exactly what ``sim.step(**inputs)``
  returns in-process (with ``ticks_per_frame=1`` the reply is ``sim.step``'s, bit for bit).
  A reset's reply carries NaN (no tick has run).
- ``"after"``: the outputs the plant shows at the first tick after the frame, what its sensors
  read once the frame's ticks have run: the plant runs that tick ahead and undoes it. A reset's
  reply carries the outputs of tick 0. This is what a controller closing a loop over the wire
  needs (its tick reads the plant, then sends the command applied from that instant, with no
  extra delay), and it needs a plant whose exported outputs do not feed through from its
  exported inputs within a tick (checked; a ``DiagramError`` names the path otherwise).

Sequence numbers: a client numbers its requests 1, 2, 3, ... and waits for the reply with the
same number, dropping any other (a duplicate or a late reply to an earlier try). The plant
answers a repeat of the last request it ran from its cache without running it again (the
request was retried because its reply was lost), and drops a request older than that (a
datagram reordered behind its retry). A request from a new client address starts a new count:
the plant serves one client at a time (two clients stepping it in turn would each see the
other's ticks, and a retry could run twice).
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np

from ..errors import DiagramError

__all__ = ["STEP", "RESET", "CLOSE", "DESCRIBE", "ERROR", "HEADER", "REPLIES", "FramedPlant", "feedthrough_paths",
           "frame_size"]

STEP, RESET, CLOSE, DESCRIBE, ERROR = 0, 1, 2, 3, 255
HEADER = struct.Struct("<BQ")
"""The header of every frame: command (unsigned byte), sequence number (unsigned 64-bit), 9 bytes."""
REPLIES = ("tick", "after")
MAX_DATAGRAM = 65507
"""The largest UDP payload over IPv4, bytes: at most 8,186 float64 values a frame."""


def frame_size(n_values: int) -> int:
    """Bytes of a frame carrying ``n_values`` float64 values."""
    return HEADER.size + 8 * n_values


def feedthrough_paths(layout) -> list[tuple[str, str]]:
    """(exported input, exported output) pairs where the output reads the input within one tick."""
    readers: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for dst, src in layout.drivers.items():
        readers.setdefault(tuple(src), []).append(tuple(dst))
    exported = {}
    for name, signal in layout.exported_outputs.items():
        block, _, port = signal.rpartition(".")
        exported.setdefault((block, port), []).append(name)
    pairs = []
    for name in layout.exported_inputs:
        seen, stack = set(), [(name, "y")]
        while stack:
            out = stack.pop()
            if out in seen:
                continue
            seen.add(out)
            for reader, port in readers.get(out, ()):
                block = layout.by_name[reader].block
                stack += [(reader, o) for o in block.outputs if block.has_feedthrough(port, o)]
        pairs += [(name, output) for out in seen for output in exported.get(out, ())]
    return sorted(set(pairs))


class FramedPlant:
    """A compiled diagram driven by request frames: the plant side of the protocol, without sockets.

    ``handle(data, client)`` takes one request datagram and returns the reply datagram (or None
    when the request is to be dropped); :class:`~palpate.diagrams.realtime.server.PlantServer`
    calls it from its socket loop, and a test can call it directly.

    Args:
        sim: a :class:`~palpate.diagrams.runtime.Simulator` with exported inputs and outputs.
        ticks_per_frame: base ticks one step frame runs, an integer >= 1.
        reply: ``"tick"`` or ``"after"`` (module docstring).
    """

    def __init__(self, sim, ticks_per_frame: int = 1, reply: str = "tick"):
        from palpate.blocks import checks

        self.sim = sim
        self.ticks_per_frame = checks.count("ticks_per_frame", ticks_per_frame)
        self.reply = checks.one_of("reply", reply, REPLIES)
        layout = sim.layout
        self.inputs = [(name, layout.by_name[name].p.stop - layout.by_name[name].p.start)
                       for name in layout.exported_inputs]
        self.outputs = [(name, sim.read(name).size) for name in layout.exported_outputs]
        self.n_in = sum(w for _, w in self.inputs)
        self.n_out = sum(w for _, w in self.outputs)
        for what, n in (("inputs", self.n_in), ("outputs", self.n_out)):
            if frame_size(n) > MAX_DATAGRAM:
                raise DiagramError(f"the plant's exported {what} take {n} float64 values, more than the "
                                   f"{(MAX_DATAGRAM - HEADER.size) // 8} one UDP datagram carries")
        if self.reply == "after":
            paths = feedthrough_paths(layout)
            if paths:
                shown = ", ".join(f"{i} -> {o}" for i, o in paths)
                raise DiagramError(f"reply='after' needs exported outputs that do not feed through from the "
                                   f"exported inputs within a tick; this plant's do: {shown} (serve it with "
                                   "reply='tick', or put a block without feedthrough on the path)")
        self._slices = []
        i = 0
        for name, width in self.inputs:
            self._slices.append((name, slice(i, i + width)))
            i += width
        self._output_slices = [layout.signals[layout.exported_outputs[name]] for name, _ in self.outputs]
        self._client = None
        self._last_seq = -1
        self._last_reply = b""
        self.frames = 0

    # -- the protocol ------------------------------------------------------------

    def describe(self) -> dict:
        """What a DESCRIBE reply carries (module docstring)."""
        layout = self.sim.layout
        initial = []
        for name, _ in self.inputs:
            initial += layout.p0[layout.by_name[name].p].tolist()
        return {"inputs": [list(p) for p in self.inputs], "outputs": [list(p) for p in self.outputs],
                "initial": initial, "dt": self.sim.dt, "ticks_per_frame": self.ticks_per_frame,
                "reply": self.reply}

    def handle(self, data: bytes, client=None) -> bytes | None:
        """The reply to one request datagram, or None to drop it (an old, reordered request)."""
        if len(data) < HEADER.size:
            return _error(0, f"a frame starts with a {HEADER.size}-byte header (<B command, <Q sequence); "
                             f"got {len(data)} bytes")
        command, seq = HEADER.unpack_from(data)
        if client != self._client:
            self._client, self._last_seq, self._last_reply = client, -1, b""
        if seq == self._last_seq:
            return self._last_reply
        if seq < self._last_seq:
            return None
        reply = self._run(command, seq, data)
        if command in (STEP, RESET):
            self._last_seq, self._last_reply = seq, reply
        return reply

    def _run(self, command: int, seq: int, data: bytes) -> bytes:
        if command == STEP:
            expected = frame_size(self.n_in)
            if len(data) != expected:
                names = ", ".join(f"{n} ({w})" for n, w in self.inputs)
                return _error(seq, f"a step frame of this plant is {expected} bytes (9 header + 8 x {self.n_in} "
                                   f"values: {names}); got {len(data)} bytes")
            values = np.frombuffer(data, dtype="<f8", count=self.n_in, offset=HEADER.size).astype(np.float64)
            try:
                out = self._step({name: values[sl] for name, sl in self._slices})
            except Exception as exc:  # noqa: BLE001 - the client gets the reason; the plant needs a reset
                return _error(seq, f"the plant failed: {type(exc).__name__}: {exc}")
            self.frames += 1
            return HEADER.pack(STEP, seq) + out.astype("<f8").tobytes()
        if command == RESET:
            self.sim.reset()
            if self.reply == "after":
                out = self._peek()
            else:
                out = np.full(self.n_out, math.nan)
            return HEADER.pack(RESET, seq) + out.astype("<f8").tobytes()
        if command == CLOSE:
            return HEADER.pack(CLOSE, seq)
        if command == DESCRIBE:
            return HEADER.pack(DESCRIBE, seq) + json.dumps(self.describe()).encode("utf-8")
        return _error(seq, f"unknown command {command}; commands: 0 step, 1 reset, 2 close, 3 describe")

    # -- stepping -----------------------------------------------------------------

    def _gather(self) -> np.ndarray:
        S = self.sim.S
        return np.concatenate([S[sl] for sl in self._output_slices]) if self._output_slices else np.zeros(0)

    def _step(self, inputs: dict) -> np.ndarray:
        sim = self.sim
        sim.step(**inputs)
        first = self._gather()
        for _ in range(self.ticks_per_frame - 1):
            sim.step()
        if self.reply == "after":
            return self._peek()
        return first

    def _peek(self) -> np.ndarray:
        """The outputs of the next tick, that tick then undone (the inputs do not reach the outputs)."""
        sim = self.sim
        snapshot, stopped = sim._snapshot(), sim.stopped_by
        try:
            sim.step()
            return self._gather()
        finally:
            sim._restore(snapshot)
            sim.stopped_by = stopped


def _error(seq: int, message: str) -> bytes:
    return HEADER.pack(ERROR, seq) + message.encode("utf-8")[:MAX_DATAGRAM - HEADER.size]
