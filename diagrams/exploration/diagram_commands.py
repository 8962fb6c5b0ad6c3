"""``palpate draw`` and ``palpate run``: a saved diagram drawn, or run, without writing Python.

Both read a diagram file (:mod:`palpate.diagrams.files`). A file that cannot be
read or built, an unknown signal or parameter, or a value a parameter refuses is
a usage error (exit 2, one line); a run that fails is exit 1.
"""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

from .cli import Param, UsageError, writable_folder

STEPS = Param("steps", "int", None, "ticks to run", "", 1, 10**12)
DURATION = Param("duration", "float", None, "simulated seconds", "s", 0.0, None, low_open=True)
LOG_EVERY = Param("log_every", "int", 1, "ticks between logged samples", "", 1, 10**12)


def _diagram(path: Path):
    """The diagram in ``path``; the classes and functions it names may come from modules of the
    current folder, as for ``python -m``."""
    import os

    from palpate.diagrams import Diagram, DiagramError

    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        return Diagram.load(path)
    except DiagramError as exc:
        raise UsageError(str(exc)) from None


def draw(args) -> int:
    """``palpate draw FILE [-o out.svg] [--engine ...]``."""
    from palpate.diagrams import DiagramError

    diagram = _diagram(args.file)
    out = args.out if args.out is not None else args.file.with_suffix(".svg")
    try:
        diagram.draw(out, engine=args.engine)
    except DiagramError as exc:
        raise UsageError(f"-o {out}: {exc}") from None
    except OSError as exc:
        raise UsageError(f"-o {out}: cannot write it ({exc.strerror or exc})") from None
    print(f"wrote {out}")
    return 0


def parse_value(text: str, where: str):
    """A number or a (nested) list of numbers, as written after ``=``: ``3``, ``-1e-3``, ``inf``, ``[0.1, 0.2]``."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        node = None

    def value(n):
        if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)) and not isinstance(n.value, bool):
            return float(n.value)
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = value(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.Name) and n.id in ("inf", "Infinity"):
            return math.inf
        if isinstance(n, (ast.List, ast.Tuple)):
            return [value(e) for e in n.elts]
        raise ValueError

    try:
        if node is None:
            raise ValueError
        return value(node)
    except ValueError:
        raise UsageError(f"{where} must be a number or a list of numbers like [0.1, 0.2], got {text!r}") from None


def _settings(items: list[str]) -> list[tuple[str, object]]:
    out = []
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name or "." not in name:
            raise UsageError(f"--set must be BLOCK.PARAM=VALUE (pid.kp=3, ref.amplitude=[0.1,0.2]), got {item!r}")
        out.append((name, parse_value(text, f"--set {name}")))
    return out


def run(args) -> int:
    """``palpate run FILE (--duration T | --steps N) [--log ...] [--set ...] [--params F] --out results.csv``."""
    from palpate.diagrams import DiagramError

    steps = None if args.steps is None else STEPS.check(args.steps, "--steps")
    duration = None if args.duration is None else DURATION.check(args.duration, "--duration")
    every = LOG_EVERY.default if args.log_every is None else LOG_EVERY.check(args.log_every, "--log-every")
    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise UsageError(f"--out must end in .csv or .npz, got {str(out)!r}")
    writable_folder(out.parent if str(out.parent) else Path("."), "--out")
    settings = _settings(args.set)
    diagram = _diagram(args.file)
    if diagram.dt is None:
        raise UsageError(f"{args.file}: the diagram has no dt; a diagram that runs on its own needs one")
    log = [s.strip() for s in args.log.split(",") if s.strip()] if args.log is not None else None
    if log is None:
        log = list(diagram.exported_outputs) or "all"
    elif not log:
        raise UsageError(f"--log must name at least one signal, got {args.log!r}")
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    try:
        sim = diagram.compile(log=log, log_every=every, progress=progress)
    except DiagramError as exc:
        raise UsageError(f"{args.file}: {exc}") from None
    if args.params is not None:
        try:
            sim.load_params(args.params)
        except (DiagramError, ValueError) as exc:
            raise UsageError(f"--params {exc}") from None
    for name, value in settings:
        try:
            sim.set_param(name, value)
        except (DiagramError, ValueError) as exc:
            raise UsageError(f"--set: {exc}") from None
    from palpate.diagrams import SimulationError, SimulationInterrupted

    try:
        res = sim.run(steps=steps, duration=duration)
    except (SimulationError, SimulationInterrupted) as stopped:  # keep what was computed, then report
        partial = stopped.result
        if partial is not None and len(partial.t):
            write_results(out, partial, list(partial.signals) if log == "all" else log)
            print(f"wrote {out}: the {len(partial.t)} samples before the run stopped", file=sys.stderr)
        raise
    names = list(res.signals) if log == "all" else log
    write_results(out, res, names)
    print(f"wrote {out}: {len(res.t)} samples of {', '.join(names)}")
    return 0


def write_results(path: Path, res, names: list[str]) -> None:
    """``res``'s signals ``names`` into ``path``: CSV (``t, a.y[0], a.y[1], ...``, floats exact) or NPZ."""
    import numpy as np

    from palpate.diagrams.io import write_atomically, write_text_atomically

    arrays = {name: np.asarray(res[name]).reshape(len(res.t), -1) for name in names}
    if path.suffix.lower() == ".npz":
        write_atomically(path, lambda fh: np.savez(fh, t=np.asarray(res.t), **arrays))
        return
    header = ["t"] + [f"{name}[{i}]" for name, a in arrays.items() for i in range(a.shape[1])]
    table = np.column_stack([np.asarray(res.t, dtype=np.float64)] + list(arrays.values()))
    lines = [",".join(header)] + [",".join(map(repr, row)) for row in table.tolist()]
    write_text_atomically(path, "\n".join(lines) + "\n")
