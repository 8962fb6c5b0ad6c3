"""The ``summary.json`` of ``palpate reproduce``: its schema, its validation, the paper's numbers.

The schema (version 1) is stable: a key listed in :data:`FIELDS` keeps its name,
unit and meaning; new keys may be added, none is renamed or removed without a
new :data:`SCHEMA_VERSION`. A summary is a JSON object::

    {
      "schema_version": 1,
      "shape":         {"raster":  {"max_error_mm": 2.1, "rms_error_mm": 0.6, ...},
                        "cycloid": {"max_error_mm": 1.9, "rms_error_mm": 0.5, ...},
                        "cycloid_reduction_pct": 9.5, ...},
      "kernel_search": {"ratio_searched": 0.81, "misclassified_rate": 0.04, ...},
      "cleft":         {"max_error_mm": 0.9, "rms_error_mm": 0.4, ...},
      "stability":     {"critical_stiffness_n_per_mm": 3.2, ...},
      "explore":       {"misclassified_rate": 0.003, "surface_max_error_mm": 0.004, ...},
      "active":        {"ratio_searched": 0.15, "misclassified_rate": 0.0, "simulated_s": 200.0},
      "meta":          {"seed": 0, "quick": false, "wall_time_s": 612.0,
                        "versions": {"palpate": "0.1.0", "python": "3.11.9", ...},
                        "experiments": {"shape": {"status": "ok", "wall_time_s": 41.2,
                                                  "reason": null, "figures": ["fig09_shape.png"]}, ...},
                        ...}
    }

Every headline value (:data:`FIELDS`) is a finite number, or ``null`` when the
experiment that measures it did not finish (its ``meta.experiments.<name>.status``
is not ``"ok"``; the reason is there). Sections may hold further keys (sweep
tables, per-seed values); they are documented by the experiment that writes
them, not checked here. :func:`validate` lists every violation;
:func:`write_summary` refuses an invalid summary and writes a valid one
atomically (a temporary file, then a rename), so an interrupted run leaves the
previous ``summary.json`` or none, never half of one.

Units: lengths in mm (a robot's path length in m), stiffness in N/mm, ratios as
fractions in [0, 1], percentages as numbers in percent, times in seconds, counts
as numbers.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path

SCHEMA_VERSION = 1

STATUSES = ("ok", "failed", "skipped", "interrupted", "not_run")

EXPLORE_PALPATIONS = "explore.palpations"
"""The summary key of the number of palpations of the whole system (the explore experiment's)."""
"""``meta.experiments.<name>.status``: finished; raised an error; skipped (written by
versions before 0.3, whose registry skipped an experiment whose module did not exist;
this one fails instead); stopped by Ctrl-C; not reached because the run was stopped."""


@dataclass(frozen=True)
class Field:
    """One headline number of the summary."""

    path: str                       # dotted key, e.g. "shape.raster.max_error_mm"
    experiment: str                 # the experiment that measures it (a key of meta.experiments)
    unit: str
    description: str
    low: float | None = None        # allowed range, inclusive
    high: float | None = None
    nullable_when_ok: bool = False  # may be null even when the experiment finished


FIELDS: tuple[Field, ...] = (
    Field("shape.raster.max_error_mm", "shape", "mm",
          "largest |fitted - true height| over the scanned area, raster scan, headline configuration", 0.0),
    Field("shape.raster.rms_error_mm", "shape", "mm",
          "RMS of fitted - true height over the scanned area, raster scan", 0.0),
    Field("shape.cycloid.max_error_mm", "shape", "mm",
          "largest |fitted - true height| over the scanned area, cycloid scan (same alignment, spacing, force)", 0.0),
    Field("shape.cycloid.rms_error_mm", "shape", "mm",
          "RMS of fitted - true height over the scanned area, cycloid scan", 0.0),
    Field("shape.cycloid_reduction_pct", "shape", "%",
          "100 (raster max error - cycloid max error) / raster max error; positive when the cycloid helps",
          None, 100.0),
    Field("shape.like_for_like_reduction_pct", "shape", "%",
          "100 (raster max error - cycloid max error) / raster max error with both scans treated alike (neither "
          "point cloud filtered); the paper's pairing is shape.cycloid_reduction_pct", None, 100.0),
    Field("shape.compensated.max_error_mm", "shape", "mm",
          "largest |fitted - true height|, cycloid scan of the kidney lobe with the indentation taken out by the "
          "in-loop stiffness estimate (beyond the paper)", 0.0),
    Field("shape.compensated.steep_max_error_mm", "shape", "mm",
          "the same on a steeper surface (a tilted saddle with a bump, slopes up to ~50 deg)", 0.0),
    Field("scan_stiffness.misclassified_rate", "scan_stiffness", "1",
          "fraction of the two-material phantom's 1 mm grid nodes misclassified by the stiffness map of one "
          "compensated scan, no discrete palpation (beyond the paper)", 0.0, 1.0),
    Field("kernel_search.ratio_searched", "kernel_search", "1",
          "R_s: nodes palpated over nodes of the full-resolution grid, two-material phantom (Fig. 11)", 0.0, 1.0),
    Field("kernel_search.misclassified_rate", "kernel_search", "1",
          "fraction of full-resolution grid nodes whose hard/soft label, interpolated from the explored "
          "nodes, differs from the ground truth", 0.0, 1.0),
    Field("cleft.max_error_mm", "cleft", "mm",
          "largest distance of the followed path to the true cleft, foam phantom (Fig. 12)", 0.0),
    Field("cleft.rms_error_mm", "cleft", "mm",
          "RMS distance of the followed path to the true cleft", 0.0),
    Field("stability.critical_stiffness_n_per_mm", "stability", "N/mm",
          "environment stiffness at which the 1 kHz force loop loses stability with the default gains; "
          "null if it stays stable over the whole range studied (then see stability.stable_up_to_n_per_mm)",
          0.0, None, nullable_when_ok=True),
    Field("explore.surface_max_error_mm", "explore", "mm",
          "explore() on the two-material phantom, every setting sensed: largest |estimated - true height| over "
          "the fitted surface's nodes (the scan force's deflection added back)", 0.0),
    Field("explore.misclassified_rate", "explore", "1",
          "explore() on the two-material phantom: fraction of the kernel search's full-resolution grid nodes "
          "whose is_stiff (palpations placed on the estimated surface) differs from the ground truth", 0.0, 1.0),
    Field("explore.feature_path_error_mm", "explore", "mm",
          "explore() on the two-material phantom: largest distance of a followed feature node to the true "
          "material boundary; null if no feature was followed", 0.0, None, nullable_when_ok=True),
    Field(EXPLORE_PALPATIONS, "explore", "count",
          "explore() on the two-material phantom: palpations made (touch-down, stiffness search, boundary "
          "following)", 0.0),
    Field("explore.simulated_s", "explore", "s",
          "explore() on the two-material phantom: simulated time of the whole exploration (touch-down, scan, "
          "palpations, feature following)", 0.0),
    Field("explore.path_length_m", "explore", "m",
          "explore() on the two-material phantom: the robot's path length (the simulated runs, and straight "
          "transits between them)", 0.0),
    Field("active.ratio_searched", "active", "1",
          "active (Gaussian-process level-set) search of the two-material phantom, physical palpation: nodes "
          "palpated over the nodes of the 1 mm grid", 0.0, 1.0),
    Field("active.misclassified_rate", "active", "1",
          "active search of the two-material phantom: fraction of the 1 mm grid's nodes whose is_stiff (the "
          "planner's Gaussian-process classifier) differs from the ground truth", 0.0, 1.0),
    Field("active.simulated_s", "active", "s",
          "active search of the two-material phantom: simulated time of the palpations plus the straight moves "
          "between them at 5 mm/s", 0.0),
)

FIELD_BY_PATH = {f.path: f for f in FIELDS}

META_REQUIRED = {
    "seed": int, "quick": bool, "wall_time_s": numbers.Real, "started_utc": str,
    "versions": dict, "experiments": dict, "command": list,
}


@dataclass(frozen=True)
class Reference:
    """A number the paper reports, and how to compare a run with it."""

    value: float | None   # None: the paper gives no number
    relation: str         # "<": an upper bound; "=": a measured value; "": none
    text: str             # what the paper says, with where


PAPER: dict[str, Reference] = {
    "shape.raster.max_error_mm": Reference(
        None, "", "not reported; the cycloid's maximum error was 7.5 % lower (Sec. 5.1)"),
    "shape.raster.rms_error_mm": Reference(None, "", "not reported"),
    "shape.cycloid.max_error_mm": Reference(
        2.5, "<", "under 2.5 mm, ex-vivo bovine kidney (Sec. 5.1, Fig. 10)"),
    "shape.cycloid.rms_error_mm": Reference(None, "", "not reported"),
    "shape.cycloid_reduction_pct": Reference(
        7.5, "=", "7.5 % lower maximum error than the raster (Sec. 5.1, Fig. 9)"),
    "shape.like_for_like_reduction_pct": Reference(
        None, "", "not reported; the paper's 7.5 % pairs the filtered cycloid with the unfiltered raster"),
    "shape.compensated.max_error_mm": Reference(
        2.5, "<", "under 2.5 mm without compensation, ex-vivo bovine kidney (Sec. 5.1, Fig. 10)"),
    "shape.compensated.steep_max_error_mm": Reference(None, "", "beyond the paper"),
    "scan_stiffness.misclassified_rate": Reference(
        None, "", "beyond the paper (future work, Sec. 6); its stiffness came from discrete palpations"),
    "kernel_search.ratio_searched": Reference(
        0.85, "=", "85 % of the full-resolution nodes, 16 x 16 mm two-material phantom, eps = 90 (Sec. 5.2, Fig. 11)"),
    "kernel_search.misclassified_rate": Reference(
        None, "", "not reported; 'a clear differentiation of material stiffness' (Sec. 5.2, Fig. 11a)"),
    "cleft.max_error_mm": Reference(
        1.5, "<", "under 1.5 mm for all points along the feature, foam phantom (Sec. 5.3.1, Fig. 12c)"),
    "cleft.rms_error_mm": Reference(None, "", "not reported"),
    "stability.critical_stiffness_n_per_mm": Reference(
        None, "", "not studied; the force loop ran on kidney tissue and on Shore A 27 / A 41 silicone"),
    "explore.surface_max_error_mm": Reference(
        None, "", "not reported for the staged system; the shape scan alone: under 2.5 mm on bovine kidney "
                  "(Sec. 5.1)"),
    "explore.misclassified_rate": Reference(
        None, "", "not reported; the stages ran separately, the stiffness search on a known surface (Sec. 5.2)"),
    "explore.feature_path_error_mm": Reference(
        None, "", "not reported for a stiffness boundary; a cleft was followed within 1.5 mm (Sec. 5.3.1)"),
    EXPLORE_PALPATIONS: Reference(None, "", "not reported for the staged system"),
    "explore.simulated_s": Reference(None, "", "not reported"),
    "explore.path_length_m": Reference(None, "", "not reported"),
    "active.ratio_searched": Reference(
        None, "", "beyond the paper; its kernel search palpated 85 % of the grid (Sec. 5.2, Fig. 11)"),
    "active.misclassified_rate": Reference(None, "", "beyond the paper"),
    "active.simulated_s": Reference(None, "", "beyond the paper"),
}


class SummaryError(ValueError):
    """A summary that does not follow the schema; the message lists every violation."""


def get(summary: dict, path: str):
    """The value at a dotted ``path`` of ``summary``; KeyError naming the missing part."""
    node = summary
    for i, part in enumerate(path.split(".")):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(".".join(path.split(".")[: i + 1]))
        node = node[part]
    return node


def put(summary: dict, path: str, value) -> None:
    """Set the value at a dotted ``path``, creating the sections on the way."""
    *parents, last = path.split(".")
    node = summary
    for part in parents:
        node = node.setdefault(part, {})
    node[last] = value


def empty_summary() -> dict:
    """A summary with every headline value null and no meta yet."""
    summary: dict = {"schema_version": SCHEMA_VERSION}
    for f in FIELDS:
        put(summary, f.path, None)
    return summary


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _range_text(f: Field) -> str:
    lo = "-inf" if f.low is None else f"{f.low:g}"
    hi = "inf" if f.high is None else f"{f.high:g}"
    return f"[{lo}, {hi}]" + ("" if f.unit == "1" else f" {f.unit}")


def validate(summary) -> list[str]:
    """Every way ``summary`` departs from the schema, one message each (empty: valid)."""
    if not isinstance(summary, dict):
        return [f"a summary is a JSON object, got {type(summary).__name__}"]
    problems = []
    if summary.get("schema_version") != SCHEMA_VERSION:
        problems.append(f"schema_version must be {SCHEMA_VERSION}, got {summary.get('schema_version')!r}")
    meta = summary.get("meta")
    experiments = {}
    if not isinstance(meta, dict):
        problems.append("meta is missing or not an object")
    else:
        for key, kind in META_REQUIRED.items():
            if key not in meta:
                problems.append(f"meta.{key} is missing")
            elif not isinstance(meta[key], kind) or (kind is int and isinstance(meta[key], bool)):
                problems.append(f"meta.{key} must be of type {kind.__name__}, got {type(meta[key]).__name__}")
        experiments = meta.get("experiments") if isinstance(meta.get("experiments"), dict) else {}
        for name, info in experiments.items():
            if not isinstance(info, dict) or info.get("status") not in STATUSES:
                status = info.get("status") if isinstance(info, dict) else info
                problems.append(f"meta.experiments.{name}.status must be one of {', '.join(STATUSES)}, got {status!r}")
        versions = meta.get("versions") if isinstance(meta.get("versions"), dict) else {}
        for key in ("palpate", "python", "numpy", "numba"):
            if isinstance(meta.get("versions"), dict) and not isinstance(versions.get(key), str):
                problems.append(f"meta.versions.{key} must be a version string")
    for f in FIELDS:
        try:
            value = get(summary, f.path)
        except KeyError:
            problems.append(f"{f.path} is missing")
            continue
        info = experiments.get(f.experiment)
        status = info.get("status") if isinstance(info, dict) else None
        if value is None:
            if status == "ok" and not f.nullable_when_ok:
                problems.append(f"{f.path} is null although experiment {f.experiment!r} finished")
            continue
        if not _is_number(value):
            problems.append(f"{f.path} must be a finite number in {_range_text(f)} or null, got {value!r}")
            continue
        if (f.low is not None and value < f.low) or (f.high is not None and value > f.high):
            problems.append(f"{f.path} = {value!r} is outside {_range_text(f)}")
        if status is not None and status != "ok":
            problems.append(f"{f.path} has a value although experiment {f.experiment!r} is {status!r}")
    return problems


def check(summary) -> None:
    """Raise :class:`SummaryError` listing every violation of the schema."""
    problems = validate(summary)
    if problems:
        raise SummaryError("summary does not follow schema version "
                           f"{SCHEMA_VERSION}: " + "; ".join(problems))


def write_summary(path: Path, summary: dict) -> None:
    """Check ``summary`` and write it to ``path`` whole or not at all."""
    from palpate.diagrams.io import write_json_atomically

    check(summary)
    write_json_atomically(Path(path), summary)


def load_summary(path: Path) -> dict:
    """Read and check a ``summary.json``."""
    import json

    summary = json.loads(Path(path).read_text())
    check(summary)
    return summary


# -- comparison with the paper -------------------------------------------------


def _fmt(value: float, unit: str) -> str:
    if unit == "1":
        return f"{100 * value:.1f} %"
    if unit == "count":
        return f"{value:.0f}"
    if unit == "%":
        return f"{value:.1f} %"
    return f"{value:.3g} {unit}"


def _paper_text(ref: Reference, unit: str) -> str:
    if ref.value is None:
        return "—"
    return ("< " if ref.relation == "<" else "") + _fmt(ref.value, unit)


def compare(path: str, value, status: str = "ok", reason: str | None = None) -> str:
    """One sentence on how this run's ``value`` at ``path`` stands against the paper."""
    f, ref = FIELD_BY_PATH[path], PAPER[path]
    if value is None:
        if status == "ok":
            return ("No value in the range studied." if f.nullable_when_ok
                    else "Not determined in this run (see the experiment's notes).")
        why = f": {reason}" if reason else ""
        return f"Not measured: the experiment was {status.replace('_', ' ')}{why}."
    mine = _fmt(value, f.unit)
    if ref.value is None:
        return f"The paper gives no number ({ref.text}); this run measured {mine}."
    theirs = _fmt(ref.value, f.unit)
    if ref.relation == "<":
        if value < ref.value:
            return f"Within the paper's bound: {mine} against under {theirs}."
        return f"Above the paper's bound: {mine} against under {theirs} ({_fmt(value - ref.value, f.unit)} more)."
    diff = value - ref.value
    scale = abs(ref.value) if ref.value else 1.0
    if abs(diff) <= 0.1 * scale:
        return f"Close to the paper: {mine} against {theirs}."
    word = "higher" if diff > 0 else "lower"
    return f"{word.capitalize()} than the paper: {mine} against {theirs}."


TABLE_ROWS: tuple[tuple[str, str], ...] = (
    ("shape.raster.max_error_mm", "Surface max error, raster (Figs. 9, 10)"),
    ("shape.cycloid.max_error_mm", "Surface max error, cycloid (Figs. 9, 10)"),
    ("shape.like_for_like_reduction_pct", "Cycloid's reduction of the max error, both treated alike"),
    ("shape.cycloid_reduction_pct", "Cycloid's reduction, the paper's pairing (filtered vs unfiltered)"),
    ("shape.compensated.max_error_mm", "Surface max error, cycloid, indentation taken out"),
    ("shape.compensated.steep_max_error_mm", "The same on a steeper surface"),
    ("scan_stiffness.misclassified_rate", "One-scan stiffness map: misclassified nodes"),
    ("kernel_search.ratio_searched", "Kernel search R_s (Fig. 11)"),
    ("kernel_search.misclassified_rate", "Segmentation: misclassified nodes (Fig. 11)"),
    ("cleft.max_error_mm", "Cleft path max error (Fig. 12)"),
    ("cleft.rms_error_mm", "Cleft path RMS error (Fig. 12)"),
    ("stability.critical_stiffness_n_per_mm", "Force-loop stability boundary"),
    ("explore.misclassified_rate", "Whole system: misclassified nodes, estimated surface"),
    ("explore.surface_max_error_mm", "Whole system: surface max error"),
    ("explore.feature_path_error_mm", "Whole system: boundary path max error"),
    (EXPLORE_PALPATIONS, "Whole system: palpations"),
    ("explore.simulated_s", "Whole system: simulated time"),
    ("explore.path_length_m", "Whole system: robot path length"),
    ("active.ratio_searched", "Active search: nodes palpated (Fig. 11 phantom)"),
    ("active.misclassified_rate", "Active search: misclassified nodes"),
    ("active.simulated_s", "Active search: simulated time"),
)


def comparison_table(summary: dict, notes: dict[str, str] | None = None) -> str:
    """The markdown table of the paper's numbers beside this run's, a sentence on each.

    ``notes`` maps a headline path to an experiment's own explanation, appended
    to the generated sentence.
    """
    notes = notes or {}
    experiments = summary.get("meta", {}).get("experiments", {})
    lines = ["| quantity | paper | this run | comment |", "|---|---:|---:|---|"]
    for path, label in TABLE_ROWS:
        f = FIELD_BY_PATH[path]
        value = get(summary, path)
        info = experiments.get(f.experiment, {})
        sentence = compare(path, value, info.get("status", "not_run"), info.get("reason"))
        if notes.get(path):
            sentence += " " + notes[path].strip()
        mine = "—" if value is None else _fmt(value, f.unit)
        lines.append(f"| {label} | {_paper_text(PAPER[path], f.unit)} | {mine} | {sentence.replace('|', '&#124;')} |")
    return "\n".join(lines) + "\n"


def schema_markdown() -> str:
    """The headline keys as a markdown table: key, unit, allowed range, meaning."""
    lines = ["| key | unit | range | meaning |", "|---|---|---|---|"]
    for f in FIELDS:
        lines.append(f"| `{f.path}` | {f.unit} | {_range_text(f)} | {f.description.replace('|', '&#124;')} |")
    return "\n".join(lines) + "\n"


def _main(argv=None) -> int:
    """``python -m palpate.diagrams.exploration.summary [FILE]``: check a summary and print its table, or print the schema."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(schema_markdown(), end="")
        return 0
    try:
        summary = load_summary(Path(args[0]))
    except (OSError, ValueError) as exc:
        print(f"palpate: error: {args[0]}: {exc}", file=sys.stderr)
        return 2
    print(comparison_table(summary), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
