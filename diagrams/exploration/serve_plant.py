"""``palpate serve-plant FILE``: a saved diagram served over UDP in the foreground.

The diagram file (:mod:`palpate.diagrams.files`) is loaded, compiled and served by
:func:`palpate.diagrams.realtime.server.serve` on ``--host``/``--port`` with the frame format
of :mod:`palpate.diagrams.realtime.frames`; the first line printed is
``serving N inputs, M outputs on udp://HOST:PORT``. It stops on a CLOSE frame (exit 0) or
Ctrl-C (exit 130). A file that cannot be read or built, or options out of range, exit 2.
"""

from __future__ import annotations

from .cli import Param, UsageError

PORT = Param("port", "int", 0, "the UDP port (0: any free port)", "", 0, 65535)
TICKS_PER_FRAME = Param("ticks_per_frame", "int", 1, "base ticks per step frame", "", 1, 10**9)


def options(p) -> None:
    """The options of ``palpate serve-plant``."""
    from pathlib import Path

    p.add_argument("file", type=Path, metavar="FILE", help="a saved diagram (.toml or .json)")
    p.add_argument("--host", default="127.0.0.1", help="the address to bind (default 127.0.0.1, loopback only)")
    p.add_argument("--port", default="0", help="the UDP port (default 0: any free port, printed)")
    p.add_argument("--ticks-per-frame", default="1", help="base ticks each step frame runs (default 1)")
    p.add_argument("--reply", choices=("tick", "after"), default="tick",
                   help="a step's reply: the outputs of the frame's first tick (tick, default) or those after "
                        "the frame (after; needs outputs that do not feed through from the inputs)")


def main(args) -> int:
    """Run ``palpate serve-plant``."""
    from palpate.diagrams import Diagram, DiagramError
    from palpate.diagrams.realtime.server import serve

    port = PORT.check(args.port, "--port")
    ticks = TICKS_PER_FRAME.check(args.ticks_per_frame, "--ticks-per-frame")
    try:
        diagram = Diagram.load(args.file)
    except DiagramError as exc:
        raise UsageError(str(exc)) from None
    if diagram.dt is None:
        raise UsageError(f"{args.file}: the diagram has no base period dt; a served diagram needs one")
    try:
        serve(diagram, args.host, port, ticks, args.reply)
    except DiagramError as exc:
        raise UsageError(f"{args.file}: {exc}") from None
    except OSError as exc:
        raise UsageError(f"--host {args.host} --port {port}: cannot serve there ({exc.strerror or exc})") from None
    return 0
