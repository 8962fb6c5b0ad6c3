"""The ``palpate`` command.

    palpate reproduce [--quick] [--out DIR] [--seed N] [--dask tcp://host:8786] [--workers N] [--only KEY,...]
    palpate demo [--out DIR] [--duration S]
    palpate scan | palpate | kernel-search | follow-cleft | explore | active-search [--config FILE] [--out DIR] [options]
    palpate bench [--quick] [--only NAME ...] [--list]
    palpate draw FILE [-o out.svg] [--engine auto|graphviz|matplotlib]
    palpate run FILE (--duration T | --steps N) [--log a.y,b.y] [--set pid.kp=3] [--params FILE] --out results.csv

Exit codes: 0 success; 1 a failed experiment (or one that cannot be
imported); 2 bad arguments or configuration, with a one-line message naming
the field and its allowed range; 130 interrupted. No traceback for user errors
(``palpate --debug ...`` shows the traceback of a failed experiment).

The experiment commands take their parameters as options or from a TOML file
(``--config FILE``): top-level keys for this command, or a table named after it
(``[scan]``, ``[follow-cleft]``), so one file can hold every command's
parameters. Keys are the options' names, with hyphens as on the command line or
underscores (``spacing-mm = 2.0`` or ``spacing_mm = 2.0``), and ``out = "folder"``.
Precedence: defaults < config file < command line. A config file is at most 1 MiB.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import tomllib
import traceback
from dataclasses import dataclass
from pathlib import Path

import palpate


class UsageError(Exception):
    """Bad arguments or configuration: exit 2 with this one-line message."""


class _Version(argparse.Action):
    """``--version``: the version read from the package metadata only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"palpate {palpate.__version__}")
        parser.exit()


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


# -- parameters: one spec gives the option, the config key, the check ---------------


@dataclass(frozen=True)
class Param:
    """One parameter of a command: option ``--name-with-dashes``, config key ``name_with_underscores``."""

    name: str
    kind: str                       # "float", "int", "str", "floats", "bool", "path"
    default: object
    help: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False          # True: low itself is not allowed
    high_open: bool = False
    choices: tuple | None = None
    length: int | None = None       # for "floats": exactly this many values

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def _range(self) -> str:
        lo = "-inf" if self.low is None else _num(self.low)
        hi = "inf" if self.high is None else _num(self.high)
        bracket = ("(" if self.low_open or self.low is None else "[") + f"{lo}, {hi}" + (
            ")" if self.high_open or self.high is None else "]")
        return bracket + (f" {self.unit}" if self.unit else "")

    def requirement(self, typed: bool = True) -> str:
        """The allowed values in words: ``a number in (0, 0.15] N`` (``typed=False``: ``in (0, 0.15] N``)."""
        if self.kind == "bool":
            return "true or false"
        if self.kind in ("str", "path"):
            return f"one of {', '.join(self.choices)}" if self.choices else "a string"
        bounded = self.low is not None or self.high is not None
        if self.kind == "floats":
            count = f"{self.length} comma-separated numbers" if self.length else "comma-separated numbers"
            return count + (f", each in {self._range()}" if bounded else (f" ({self.unit})" if self.unit else ""))
        what = "a number" if self.kind == "float" else "an integer"
        if not bounded:
            return what + (f" ({self.unit})" if self.unit else "")
        return (f"{what} in " if typed else "in ") + self._range()

    def _in_range(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
            return False
        if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
            return False
        return True

    def check(self, value, label: str):
        """``value`` (from a TOML file or an option's text) converted and checked, or :class:`UsageError`.

        A value of the wrong type says what type is wanted (``must be a number in
        (0, 0.15] N, got 'abc'``); a number out of range says the range (``must be
        in (0, 0.15] N, got -0.1``).
        """
        bad = UsageError(f"{label} must be {self.requirement()}, got {value!r}")
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            raise bad
        if self.kind in ("str", "path"):
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise bad
            return Path(value) if self.kind == "path" else value
        if self.kind == "floats":
            items = value.split(",") if isinstance(value, str) else value
            if not isinstance(items, (list, tuple)) or (self.length and len(items) != self.length) or not items:
                raise bad
            numbers = tuple(self._number(v, bad, float) for v in items)
            if not all(self._in_range(v) for v in numbers):
                raise UsageError(f"{label} must be {self.requirement()}, got {','.join(f'{v:g}' for v in numbers)}")
            return numbers
        kind = float if self.kind == "float" else int
        number = self._number(value, bad, kind)
        if not self._in_range(float(number)):
            raise UsageError(f"{label} must be {self.requirement(typed=False)}, got {number!r}")
        return number

    @staticmethod
    def _number(value, bad, kind):
        if isinstance(value, str):
            try:
                value = kind(value.strip())
            except ValueError:
                raise bad from None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and not isinstance(value, int)):
            raise bad
        return kind(value)


def _num(v: float) -> str:
    """A bound as written: 0.15, 3600, 4294967295."""
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


SEED = Param("seed", "int", 0, "base seed of every random draw", low=0, high=2**32 - 1)
CONFIG_HELP = ("TOML file with this command's parameters: keys as the options, hyphens or underscores "
               "(spacing-mm = 2.0 or spacing_mm = 2.0), and out = \"folder\"; at most 1 MiB")
CONFIG_MAX_BYTES = 2**20
"""The largest ``--config`` file read (1 MiB)."""

SCAN_PARAMS = (
    Param("pattern", "str", "both", "scan pattern: raster, cycloid, or both (Figs. 9, 10)",
          choices=("raster", "cycloid", "both")),
    Param("force", "float", 0.075, "normal force setpoint of the hybrid controller", "N", 0.0, 0.15, low_open=True),
    Param("spacing_mm", "float", 2.0, "raster line spacing", "mm", 0.0, 10.0, low_open=True),
    Param("a_mm", "float", 1.0 / math.pi, "cycloid parameter a of Eq. (3)", "mm", 0.0, 10.0, low_open=True),
    Param("b_mm", "float", 2.0, "cycloid parameter b of Eq. (3)", "mm", 0.0, 10.0, low_open=True),
    Param("friction", "float", 0.1, "probe-tissue Coulomb friction coefficient", "", 0.0, 1.0),
    SEED,
)
PALPATE_PARAMS = (
    Param("x_mm", "float", 4.0, "palpated point on the two-material phantom, x", "mm", 0.0, 16.0),
    Param("y_mm", "float", 4.0, "palpated point on the two-material phantom, y", "mm", 0.0, 16.0),
    Param("amplitude_mm", "float", 0.1, "peak-to-peak excitation amplitude", "mm", 0.0, 1.0, low_open=True),
    Param("frequencies", "floats", (0.8, 0.9, 1.0), "excitation frequency on u, v, w of the local frame",
          "Hz", 0.0, 50.0, low_open=True, length=3),
    SEED,
)
KERNEL_SEARCH_PARAMS = (
    Param("step_min_mm", "float", 1.0, "finest node spacing", "mm", 0.0, 16.0, low_open=True),
    Param("step_max_mm", "float", 4.0, "initial node spacing (step_min_mm times a power of two)", "mm",
          0.0, 16.0, low_open=True),
    Param("criterion", "str", "V", "the compared stiffness: V (Eq. 18, the paper's) or K_nn (normal stiffness)",
          choices=("K_nn", "V")),
    Param("eps", "float", None, "threshold on the criterion's change between neighbours, N/mm for K_nn, "
          "N^3/mm^3 for V (default: half the contrast between the materials)", "", 0.0, None),
    Param("mode", "str", "physical", "physical: palpate every node; function: read K from the phantom's map",
          choices=("physical", "function")),
    SEED,
)
CLEFT_PARAMS = (
    Param("phantom", "str", "foam", "foam (Fig. 12, sinusoidal cut) or fissure (Fig. 13, kidney)",
          choices=("foam", "fissure")),
    Param("distance_mm", "float", None, "distance to travel along the cleft (default: the cleft's length)", "mm",
          0.0, 500.0, low_open=True),
    Param("mu_p_mm", "float", None, "predictor step along the least-stiffness direction (default: the cleft "
          "follower's, 1 mm)", "mm", 0.0, 10.0, low_open=True),
    Param("mu_c_mm", "float", None, "first corrector step along the sensed force (default: the cleft follower's, "
          "0.25 mm)", "mm", 0.0, 10.0, low_open=True),
    Param("eps_f", "float", None, "the corrector stops when |f| is below this (default: the cleft follower's, "
          "0.01 N)", "N", 0.0, 1.0, low_open=True),
    Param("amplitude_mm", "float", 5.0, "foam cleft: amplitude of the sinusoidal cut", "mm", 0.0, 50.0,
          low_open=True),
    Param("wavelength_mm", "float", 40.0, "foam cleft: wavelength of the sinusoidal cut", "mm", 1.0, 500.0),
    Param("friction", "float", 0.1, "probe-tissue Coulomb friction coefficient", "", 0.0, 1.0),
    Param("quick", "bool", False, "at most 10 mm of path"),
    SEED,
)
EXPLORE_PARAMS = (
    Param("phantom", "str", "two-material", "the organ explored: two-material (the Fig. 11 silicone phantom) or "
          "kidney-inclusion (the kidney lobe with a stiff disc); explore is told nothing about it",
          choices=("two-material", "kidney-inclusion")),
    Param("area_mm", "floats", None, "the area explored, x_min,x_max,y_min,y_max (default: the phantom's: "
          "0,16,0,16 or -10,10,-10,10; with a leading minus write --area-mm=-9,5,-4,10)", "mm", -100.0, 100.0, length=4),
    Param("pattern", "str", "cycloid", "shape scan pattern", choices=("cycloid", "raster")),
    Param("quick", "bool", False, "scan lines 3 mm apart instead of 2 mm"),
    SEED,
)
ACTIVE_SEARCH_PARAMS = (
    Param("phantom", "str", "fig11", "the phantom: fig11 (the two-material phantom of Fig. 11), round (one stiff "
          "disc) or two (two stiff discs), each 16 x 16 mm", choices=("fig11", "round", "two")),
    Param("mode", "str", "physical", "physical: palpate every node chosen; function: read K from the phantom's map "
          "with relative noise", choices=("physical", "function")),
    Param("relative_noise", "float", 0.05, "function mode: relative noise on K's entries", "", 0.0, 1.0),
    Param("compare", "bool", False, "also run the kernel search on the same phantom"),
    SEED,
)
COMMAND_PARAMS = {"scan": SCAN_PARAMS, "palpate": PALPATE_PARAMS, "kernel-search": KERNEL_SEARCH_PARAMS,
                  "follow-cleft": CLEFT_PARAMS, "explore": EXPLORE_PARAMS, "active-search": ACTIVE_SEARCH_PARAMS}
COMMAND_HELP = {
    "scan": "shape scan of the kidney-lobe phantom: raster and cycloid (Figs. 9, 10)",
    "palpate": "palpate one point of the two-material phantom: K, B, M and V",
    "kernel-search": "stiffness map of the two-material phantom by kernel search (Fig. 11)",
    "follow-cleft": "follow a cleft with the predictor-corrector (Figs. 12, 13)",
    "explore": "the whole system on an unknown organ: shape scan, stiffness on the estimated surface, "
               "the features found; every setting sensed",
    "active-search": "locate a stiffness boundary with a Gaussian-process level-set planner (beyond the paper)",
}


def _add_params(parser: argparse.ArgumentParser, params) -> None:
    for p in params:
        if p.kind == "bool":
            parser.add_argument(p.flag, dest=p.name, action=argparse.BooleanOptionalAction, default=None,
                                help=f"{p.help} (default {str(p.default).lower()})")
        else:
            shown = None if p.default is None else ",".join(f"{v:g}" for v in p.default) if p.kind == "floats" else (
                f"{p.default:.4g}" if isinstance(p.default, float) else p.default)
            parser.add_argument(p.flag, dest=p.name, metavar=p.name.split("_")[0].upper() if p.kind != "str" else None,
                                choices=None, default=None,
                                help=f"{p.help}; {p.requirement()}" + ("" if p.default is None else f" (default {shown})"))


def load_config(path: Path, command: str, params) -> dict:
    """The parameters in a TOML file for ``command``, checked; :class:`UsageError` naming the bad field."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(CONFIG_MAX_BYTES + 1)
        if len(data) > CONFIG_MAX_BYTES:
            raise UsageError(f"--config {path}: larger than {CONFIG_MAX_BYTES // 2**20} MiB; not a parameter file")
        raw = tomllib.loads(data.decode("utf-8-sig"))
    except FileNotFoundError:
        raise UsageError(f"--config: no such file: {path}") from None
    except IsADirectoryError:
        raise UsageError(f"--config: {path} is a folder, not a TOML file") from None
    except OSError as exc:
        raise UsageError(f"--config: cannot read {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"--config {path}: not valid TOML: {exc}") from None
    by_name = {p.name: p for p in params}
    tables = {command, command.replace("-", "_")}
    others = set(COMMAND_PARAMS) | {c.replace("-", "_") for c in COMMAND_PARAMS} | {"reproduce", "demo", "bench"}
    values = {}
    merged = _config_keys(path, {k: v for k, v in raw.items() if not isinstance(v, dict)})
    for name, table in raw.items():
        if isinstance(table, dict):
            if name in tables:
                merged.update(_config_keys(path, table))
            elif name not in others:
                raise UsageError(f"{path}: unknown table [{name}] (this command reads top-level keys or [{command}])")
    for key, (written, value) in merged.items():
        if key == "out":
            if not isinstance(value, str) or not value:
                raise UsageError(f"out in {path} must be a folder name (a string), got {value!r}")
            values["out"] = Path(value)
            continue
        if key not in by_name:
            raise UsageError(f"{path}: unknown field {written!r} for {command} (known: {', '.join(by_name)}, out; "
                             "hyphens may replace underscores)")
        values[key] = by_name[key].check(value, f"{written} in {path}")
    return values


def _config_keys(path: Path, table: dict) -> dict:
    """``{name with underscores: (key as written, value)}``; a field written both ways is refused."""
    out = {}
    for key, value in table.items():
        name = key.replace("-", "_")
        if name in out:
            raise UsageError(f"{path}: {out[name][0]!r} and {key!r} are the same field; give it once")
        out[name] = (key, value)
    return out


def resolve_params(args, command: str, params) -> dict:
    """Defaults, overridden by ``--config``, overridden by options; each checked.

    A config file's ``out`` comes back under ``"out"`` (a Path) when the file gives one.
    """
    values = {p.name: p.default for p in params}
    if getattr(args, "config", None) is not None:
        values.update(load_config(args.config, command, params))
    for p in params:
        given = getattr(args, p.name, None)
        if given is not None:
            values[p.name] = p.check(given, p.flag)
    return values


# -- the parser ---------------------------------------------------------------------


def _parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; of the commands in :data:`COMMANDS` only the one ``argv`` names gets its options
    (so their modules load only when used)."""
    parser = _Parser(prog="palpate", description="Block-diagram control in one compiled loop; the paper's experiments.")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failed experiment")
    parser.add_argument("--version", action=_Version, help="show palpate's version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    rep = sub.add_parser("reproduce", help="run the paper's experiments; write figures, summary.json, report.md",
                         description="Run the paper's experiments in simulation and write one PNG per figure, "
                         "summary.json and report.md into --out. --quick takes under 3 minutes on 2 cores; "
                         "the full run states its expected time when it starts.")
    rep.add_argument("--quick", action="store_true", help="reduced sizes (what CI runs; under 3 minutes)")
    rep.add_argument("--out", type=Path, default=Path("palpate-reproduce"),
                     help="output folder (default: ./palpate-reproduce)")
    rep.add_argument("--seed", default=None, help=f"base seed; {SEED.requirement()} (default 0)")
    rep.add_argument("--dask", metavar="ADDRESS", default=None,
                     help="run parameter points on the Dask cluster of this scheduler (tcp://host:8786)")
    rep.add_argument("--workers", default=None,
                     help="local worker processes (default: one per core; 1: in this process)")
    rep.add_argument("--only", default=None, metavar="KEY,...", help="run only these experiments "
                     "(keys: shape, scan_stiffness, fig6, kernel_search, cleft, stability, explore, active)")
    rep.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="a progress bar per experiment (default: when stderr is a terminal)")

    demo = sub.add_parser("demo", help="run a closed-loop example; write a plot and a summary")
    demo.add_argument("--out", type=Path, default=Path("palpate-demo"), help="output folder (default: ./palpate-demo)")
    demo.add_argument("--duration", default=None, help="simulated seconds (default 10, range (0, 3600])")

    for command, params in COMMAND_PARAMS.items():
        p = sub.add_parser(command, help=COMMAND_HELP[command], description=COMMAND_HELP[command] + ".")
        p.add_argument("--config", type=Path, default=None, metavar="FILE", help=CONFIG_HELP)
        p.add_argument("--out", type=Path, default=None, help=f"output folder (default: the config file's out, else ./palpate-{command})")
        _add_params(p, params)

    bench = sub.add_parser("bench", help="run the benchmarks in benchmarks/ (python -m benchmarks.run and the others)")
    bench.add_argument("--quick", action="store_true", help="pass --quick to the benchmarks that take it")
    bench.add_argument("--only", action="append", default=None, metavar="NAME",
                       help="run only this benchmark (repeatable; see --list)")
    bench.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    chosen = words[0] if words else None
    for name, command in COMMANDS.items():
        p = sub.add_parser(name, help=command.help, description=command.description or command.help + ".")
        if name == chosen:
            (_imported(command.options) if isinstance(command.options, str) else command.options)(p)
    return parser


# -- commands in a table: options here, the implementation imported when the command runs ------


@dataclass(frozen=True)
class Command:
    """A subcommand: its one-line help; what adds its options to its parser (a function, or
    ``"module:function"`` imported only when this command is the one run); and ``"module:function"``
    that runs it (``function(args) -> exit code``; raise :class:`UsageError` for bad arguments),
    imported only when the command runs. So ``palpate --help`` and ``--version`` import nothing heavy."""

    help: str
    options: object
    run: str
    description: str = ""


def _draw_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, metavar="FILE", help="a saved diagram (.toml or .json)")
    p.add_argument("-o", "--out", type=Path, default=None,
                   help="the picture, .svg, .png or .pdf (default: FILE with .svg)")
    p.add_argument("--engine", choices=("auto", "graphviz", "matplotlib"), default="auto",
                   help="graphviz (the dot program), matplotlib (needs nothing else), or auto: graphviz when "
                        "dot is on PATH (default)")


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, metavar="FILE", help="a saved diagram (.toml or .json)")
    length = p.add_mutually_exclusive_group(required=True)
    length.add_argument("--duration", metavar="T", default=None, help="simulated seconds")
    length.add_argument("--steps", metavar="N", default=None, help="ticks")
    p.add_argument("--log", metavar="A.Y,B.Y", default=None,
                   help="signals to record, comma-separated (default: the exported outputs, or every output "
                        "when there are none)")
    p.add_argument("--log-every", metavar="N", default=None, help="record one sample every N ticks (default 1)")
    p.add_argument("--set", metavar="BLOCK.PARAM=VALUE", action="append", default=[],
                   help="set a parameter before the run: pid.kp=3 or ref.amplitude=[0.1,0.2] (repeatable)")
    p.add_argument("--params", type=Path, metavar="FILE", default=None,
                   help="parameters from a JSON file that sim.save_params wrote (applied before --set)")
    p.add_argument("--out", type=Path, required=True,
                   help="results: .csv (columns t, a.y[0], a.y[1], ...) or .npz (one array per signal, and t)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="a progress bar on long runs (default: when stderr is a terminal)")


COMMANDS = {
    "draw": Command("draw a saved diagram: SVG, PNG or PDF", _draw_options,
                    "palpate.diagrams.exploration.diagram_commands:draw"),
    "run": Command("run a saved diagram and write the logged signals to CSV or NPZ", _run_options,
                   "palpate.diagrams.exploration.diagram_commands:run"),
}
COMMANDS["serve-plant"] = Command(
    "serve a saved diagram's exported ports over UDP (frames of palpate.diagrams.realtime.frames)",
    lambda p: _imported("palpate.diagrams.exploration.serve_plant:options")(p),
    "palpate.diagrams.exploration.serve_plant:main")
COMMANDS["export"] = Command(
    "export a diagram as a C object file and header (palpate.diagrams.export)",
    lambda p: _imported("palpate.diagrams.export:command_options")(p), "palpate.diagrams.export:command")
COMMANDS["blocks"] = Command(
    "list every public block: name, kind, where to import it from (palpate.diagrams.catalogue)",
    lambda p: _imported("palpate.diagrams.catalogue:command_options")(p), "palpate.diagrams.catalogue:command")


# -- commands ---------------------------------------------------------------------

DURATION = Param("duration", "float", 10.0, "simulated seconds", "seconds", 0.0, 3600.0, low_open=True)
WORKERS = Param("workers", "int", None, "local worker processes", "", 1, 256)


def writable_folder(path: Path, flag: str = "--out") -> Path:
    """``path`` created if need be and checked writable by writing a file into it, or :class:`UsageError`."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".palpate-write-test-"):
            pass
    except FileExistsError:
        raise UsageError(f"{flag} {path}: exists and is not a folder") from None
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


def _demo(args) -> int:
    duration = DURATION.default if args.duration is None else DURATION.check(args.duration, "--duration")
    writable_folder(args.out)
    from palpate.diagrams.demo import run_demo

    summary = run_demo(args.out, duration=duration)
    print(summary["text"])
    return 0


def _reproduce(args) -> int:
    from . import runner as R
    from palpate.diagrams.sweep import SweepError

    seed = 0 if args.seed is None else SEED.check(args.seed, "--seed")
    workers = None if args.workers is None else WORKERS.check(args.workers, "--workers")
    experiments = list(R.EXPERIMENTS)
    if args.only is not None:
        keys = [k.strip() for k in args.only.split(",") if k.strip()]
        known = [e.key for e in experiments]
        if not keys:
            raise UsageError(f"--only must name at least one experiment among {', '.join(known)}, got {args.only!r}")
        for k in keys:
            if k not in known:
                raise UsageError(f"--only must name experiments among {', '.join(known)}, got {k!r}")
        experiments = [e for e in experiments if e.key in keys]
    if args.dask is not None and "://" not in args.dask:
        raise UsageError(f"--dask must be a scheduler address like tcp://host:8786, got {args.dask!r}")
    writable_folder(args.out)
    if args.quick:
        plan = sum(e.quick_budget_s for e in experiments)
        print(f"palpate reproduce --quick: {len(experiments)} experiment{'s' if len(experiments) != 1 else ''}, planned about {R.duration(plan)} "
              f"(limit {R.duration(R.QUICK_BUDGET_S)}) -> {args.out}", file=sys.stderr)
    else:
        print(f"palpate reproduce: full run, expected about {R.duration(R.expected_full_time_s(experiments))} "
              f"on 2 cores (--quick: under {R.duration(R.QUICK_BUDGET_S)}) -> {args.out}", file=sys.stderr)
    try:
        run = R.reproduce(args.out, quick=args.quick, seed=seed, scheduler=args.dask, workers=workers,
                          experiments=experiments, progress=args.progress)
    except SweepError as exc:  # the scheduler cannot be reached: a bad --dask
        raise UsageError(f"--dask: {exc}") from None
    meta = run.summary["meta"]
    counts = {}
    for info in meta["experiments"].values():
        counts[info["status"]] = counts.get(info["status"], 0) + 1
    done = ", ".join(f"{n} {s.replace('_', ' ')}" for s, n in counts.items())
    print(f"palpate reproduce: {done} in {R.duration(meta['wall_time_s'])}; wrote "
          f"{', '.join(str(args.out / f) for f in run.files)}")
    return run.exit_code


def _experiment_command(args) -> int:
    from . import runner as R

    command = args.command
    params = resolve_params(args, command, COMMAND_PARAMS[command])
    configured_out = params.pop("out", None)
    _cross_check(command, params)
    out = writable_folder(args.out if args.out is not None else configured_out or Path(f"palpate-{command}"))
    result = R.run_single(command, params, out, progress=None)
    from palpate.diagrams.io import write_json_atomically

    record = {"command": command, "params": {k: (str(v) if isinstance(v, Path) else v) for k, v in params.items()},
              "values": R._plain(result.values), "details": R._plain(result.details)}
    write_json_atomically(out / f"{command}.json", record)
    print(result.text.strip())
    print(f"wrote {out / (command + '.json')}" + "".join(f", {out / f}" for f in result.figures))
    return 0


def _cross_check(command: str, params: dict) -> None:
    """Constraints between parameters, named by their options."""
    if command == "kernel-search":
        ratio = params["step_max_mm"] / params["step_min_mm"]
        level = round(math.log2(ratio)) if ratio >= 1 else -1
        if level < 0 or abs(ratio - 2.0 ** level) > 1e-9 * ratio:
            raise UsageError(f"--step-max-mm must be --step-min-mm times a power of two (1, 2, 4, ...), got "
                             f"{params['step_max_mm']:g} / {params['step_min_mm']:g} = {ratio:g}")
        n = 16.0 / params["step_max_mm"]
        if abs(n - round(n)) > 1e-9 * n:
            raise UsageError(f"--step-max-mm must divide the phantom's 16 mm side, got {params['step_max_mm']:g}")
    if command == "explore" and params["area_mm"] is not None:
        from .pipeline import explore_phantom

        x0, x1, y0, y1 = params["area_mm"]
        if not (x1 - x0 >= 2.0 and y1 - y0 >= 2.0):
            raise UsageError(f"--area-mm must be x_min,x_max,y_min,y_max with x_max - x_min and y_max - y_min at "
                             f"least 2 mm, got {','.join(f'{v:g}' for v in params['area_mm'])}")
        tissue = explore_phantom(params["phantom"]).tissue
        gx, gy = 1e3 * tissue.surface.x, 1e3 * tissue.surface.y
        if x0 < gx[0] or x1 > gx[-1] or y0 < gy[0] or y1 > gy[-1]:
            raise UsageError(f"--area-mm must lie on the {params['phantom']} phantom, within "
                             f"{gx[0]:g},{gx[-1]:g},{gy[0]:g},{gy[-1]:g} mm, got "
                             f"{','.join(f'{v:g}' for v in params['area_mm'])}")


BENCH_ROOT = Path(__file__).resolve().parents[2] / "benchmarks"


def benchmark_scripts(root: Path = BENCH_ROOT) -> list[str]:
    """The runnable benchmark modules: ``run`` first, then every ``bench_*.py``, as ``benchmarks.<name>``."""
    if not (root / "run.py").exists():
        return []
    names = ["run"] + sorted(p.stem for p in root.glob("bench_*.py"))
    return [f"benchmarks.{n}" for n in names]


def _bench(args) -> int:
    scripts = benchmark_scripts()
    if not scripts:
        print(f"palpate: error: no benchmarks found in {BENCH_ROOT} (they live in the source checkout, "
              "not in an installed wheel)", file=sys.stderr)
        return 1
    if args.list:
        print("\n".join(s.split(".", 1)[1] for s in scripts))
        return 0
    if args.only:
        known = {s.split(".", 1)[1]: s for s in scripts}
        for name in args.only:
            if name not in known:
                raise UsageError(f"--only must name a benchmark among {', '.join(known)}, got {name!r}")
        scripts = [known[n] for n in args.only]
    failed = []
    for module in scripts:
        cmd = [sys.executable, "-m", module]
        source = (BENCH_ROOT / (module.split(".", 1)[1] + ".py")).read_text()
        if args.quick and '"--quick"' in source:
            cmd.append("--quick")
        print(f"palpate bench: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        code = subprocess.call(cmd, cwd=BENCH_ROOT.parent)
        if code != 0:
            failed.append(f"{module} (exit {code})")
    if failed:
        print(f"palpate: error: benchmarks failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _imported(target: str):
    import importlib

    module, _, function = target.partition(":")
    return getattr(importlib.import_module(module), function)


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (partial results kept, workers stopped), then exit 143."""


def main(argv: list[str] | None = None) -> int:
    """The ``palpate`` command: exit 0, 1 (an experiment failed), 2 (bad usage), 130 (Ctrl-C), 143 (SIGTERM).

    Runs check that every value stays finite (``$PALPATE_CHECK_FINITE``, default 1 here).
    """
    terminated = False

    def on_sigterm(signum, frame):
        nonlocal terminated
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
        terminated = True
        raise Terminated("terminated (SIGTERM)")

    in_main_thread = threading.current_thread() is threading.main_thread()
    previous_handler = signal.signal(signal.SIGTERM, on_sigterm) if in_main_thread else None
    previous_check = os.environ.get("PALPATE_CHECK_FINITE")
    os.environ.setdefault("PALPATE_CHECK_FINITE", "1")
    try:
        code = _main(argv)
    finally:
        if previous_handler is not None:
            signal.signal(signal.SIGTERM, previous_handler)
        if previous_check is None:
            os.environ.pop("PALPATE_CHECK_FINITE", None)
    if terminated:
        print("palpate: terminated (SIGTERM); kept what finished", file=sys.stderr)
        return 143
    return code


def _main(argv: list[str] | None) -> int:
    args = _parser(argv).parse_args(argv)
    handlers = {"demo": _demo, "reproduce": _reproduce, "bench": _bench}
    handler = handlers.get(args.command, _experiment_command)
    if args.command in COMMANDS:
        handler = _imported(COMMANDS[args.command].run)
    try:
        return handler(args)
    except UsageError as exc:
        print(f"palpate: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        if not isinstance(exc, Terminated):
            print("palpate: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (palpate blocks | head): stop quietly, as a C tool would
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:  # noqa: BLE001 - a failed experiment: one line, exit 1
        if args.debug or os.environ.get("PALPATE_DEBUG"):
            traceback.print_exc()
        text = str(exc).strip().splitlines()
        print(f"palpate: error: {args.command} failed: {type(exc).__name__}: {text[0] if text else ''} "
              "(palpate --debug shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
