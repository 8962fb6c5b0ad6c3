"""The ``palpate`` command.

Exit codes: 0 success, 1 a failed run, 2 bad arguments (a one-line message, no traceback).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"palpate: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="palpate", description="Block-diagram control in one compiled loop; the paper's experiments.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="run a closed-loop example; write a plot and a summary")
    demo.add_argument("--out", type=Path, default=Path("palpate-demo"), help="output folder (default: ./palpate-demo)")
    demo.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10, range (0, 3600])")
    return parser


def _demo(args) -> int:
    if not 0 < args.duration <= 3600:
        print(f"palpate: error: --duration must be in (0, 3600] seconds, got {args.duration}", file=sys.stderr)
        return 2
    from .demo import run_demo

    summary = run_demo(args.out, duration=args.duration)
    print(summary["text"])
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return {"demo": _demo}[args.command](args)
    except KeyboardInterrupt:
        print("palpate: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
