"""The summary.json schema: validation, atomic writes, the comparison with the paper."""

import json
import os

import pytest

from palpate.diagrams import io as palpate_io
from palpate.diagrams.exploration import summary as S


def valid_summary(status="ok"):
    s = S.empty_summary()
    s["meta"] = {
        "seed": 3, "quick": True, "wall_time_s": 1.5, "started_utc": "2026-01-01T00:00:00+00:00",
        "command": ["palpate", "reproduce"],
        "versions": {"palpate": "0.1.0", "python": "3.11.0", "numpy": "2.0", "numba": "0.60"},
        "experiments": {k: {"status": status} for k in ("shape", "kernel_search", "cleft", "stability")},
    }
    if status == "ok":
        for f in S.FIELDS:
            S.put(s, f.path, 0.5)
    return s


def test_the_brief_keys_are_in_the_schema():
    required = {"shape.raster.max_error_mm", "shape.cycloid.max_error_mm", "shape.cycloid_reduction_pct",
                "kernel_search.ratio_searched", "kernel_search.misclassified_rate", "cleft.max_error_mm",
                "cleft.rms_error_mm", "stability.critical_stiffness_n_per_mm"}
    assert required <= set(S.FIELD_BY_PATH)
    assert set(S.PAPER) == set(S.FIELD_BY_PATH)
    assert {p for p, _ in S.TABLE_ROWS} <= set(S.FIELD_BY_PATH)


def test_the_explore_keys_are_in_the_schema_with_units_and_ranges():
    units = {"explore.surface_max_error_mm": "mm", "explore.misclassified_rate": "1",
             "explore.feature_path_error_mm": "mm", S.EXPLORE_PALPATIONS: "count", "explore.simulated_s": "s",
             "explore.path_length_m": "m"}
    for path, unit in units.items():
        f = S.FIELD_BY_PATH[path]
        assert (f.experiment, f.unit, f.low) == ("explore", unit, 0.0)
    assert S.FIELD_BY_PATH["explore.misclassified_rate"].high == 1.0
    assert S.FIELD_BY_PATH["explore.feature_path_error_mm"].nullable_when_ok  # no feature followed
    s = valid_summary()
    s["meta"]["experiments"]["explore"] = {"status": "ok"}
    S.put(s, "explore.misclassified_rate", 1.2)
    S.put(s, "explore.feature_path_error_mm", None)
    assert S.validate(s) == ["explore.misclassified_rate = 1.2 is outside [0, 1]"]
    assert "this run measured 167" in S.compare(S.EXPLORE_PALPATIONS, 167.0)
    assert "this run measured 0.3 %" in S.compare("explore.misclassified_rate", 0.003)


@pytest.mark.parametrize("status", ["ok", "skipped", "failed", "interrupted", "not_run"])
def test_complete_summaries_validate(status):
    assert S.validate(valid_summary(status)) == []


@pytest.mark.parametrize("change, message", [
    (lambda s: s["shape"]["raster"].pop("max_error_mm"), "shape.raster.max_error_mm is missing"),
    (lambda s: s["cleft"].__setitem__("max_error_mm", "1.2"), "cleft.max_error_mm must be a finite number"),
    (lambda s: s["cleft"].__setitem__("max_error_mm", True), "cleft.max_error_mm must be a finite number"),
    (lambda s: s["kernel_search"].__setitem__("ratio_searched", 1.5), "kernel_search.ratio_searched = 1.5 is outside [0, 1]"),
    (lambda s: s["cleft"].__setitem__("rms_error_mm", -0.1), "outside [0, inf] mm"),
    (lambda s: s["cleft"].__setitem__("rms_error_mm", None), "cleft.rms_error_mm is null although experiment 'cleft' finished"),
    (lambda s: s["meta"]["experiments"]["shape"].__setitem__("status", "done"), "meta.experiments.shape.status must be one of"),
    (lambda s: s["meta"].pop("seed"), "meta.seed is missing"),
    (lambda s: s["meta"].__setitem__("seed", "0"), "meta.seed must be of type int"),
    (lambda s: s["meta"]["versions"].pop("numba"), "meta.versions.numba must be a version string"),
    (lambda s: s.__setitem__("schema_version", 0), "schema_version must be 1"),
    (lambda s: s.pop("meta"), "meta is missing"),
])
def test_violations_are_named(change, message):
    s = valid_summary()
    change(s)
    problems = S.validate(s)
    assert any(message in p for p in problems), problems
    with pytest.raises(S.SummaryError, match="does not follow schema"):
        S.check(s)


def test_a_value_of_an_unfinished_experiment_is_refused():
    s = valid_summary("skipped")
    s["cleft"]["max_error_mm"] = 1.0
    assert any("has a value although experiment 'cleft' is 'skipped'" in p for p in S.validate(s))


def test_stability_may_be_null_when_the_loop_never_loses_stability():
    s = valid_summary()
    s["stability"]["critical_stiffness_n_per_mm"] = None
    assert S.validate(s) == []


def test_write_summary_refuses_an_invalid_summary(tmp_path):
    s = valid_summary()
    s["cleft"]["max_error_mm"] = float("nan")
    with pytest.raises(S.SummaryError):
        S.write_summary(tmp_path / "summary.json", s)
    assert list(tmp_path.iterdir()) == []


def test_write_and_load_round_trip(tmp_path):
    s = valid_summary()
    S.write_summary(tmp_path / "summary.json", s)
    assert S.load_summary(tmp_path / "summary.json") == s


class _Interrupting:
    """A file object that writes half of what it is given, then raises (Ctrl-C or a crash mid-write)."""

    def __init__(self, fh, exc):
        self.fh, self.exc = fh, exc

    def write(self, text):
        self.fh.write(text[: len(text) // 2])
        self.fh.flush()
        raise self.exc

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.fh.close()


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(28, "No space left on device")])
def test_an_interrupted_write_leaves_the_previous_summary_whole(tmp_path, monkeypatch, exc):
    old = valid_summary()
    S.write_summary(tmp_path / "summary.json", old)
    before = (tmp_path / "summary.json").read_bytes()
    real_fdopen = os.fdopen
    monkeypatch.setattr(palpate_io.os, "fdopen", lambda fd, mode="r": _Interrupting(real_fdopen(fd, mode), exc))
    new = valid_summary()
    new["meta"]["seed"] = 4
    with pytest.raises(type(exc)):
        S.write_summary(tmp_path / "summary.json", new)
    assert (tmp_path / "summary.json").read_bytes() == before
    assert json.loads(before)["meta"]["seed"] == 3
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # no temporary file left


def test_an_interrupted_first_write_leaves_no_summary(tmp_path, monkeypatch):
    real_fdopen = os.fdopen
    monkeypatch.setattr(palpate_io.os, "fdopen",
                        lambda fd, mode="r": _Interrupting(real_fdopen(fd, mode), KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        S.write_summary(tmp_path / "summary.json", valid_summary())
    assert list(tmp_path.iterdir()) == []


def test_sentences_against_the_paper():
    assert S.compare("cleft.max_error_mm", 0.9).startswith("Within the paper's bound: 0.9 mm against under 1.5 mm")
    assert S.compare("cleft.max_error_mm", 2.0).startswith("Above the paper's bound")
    assert S.compare("kernel_search.ratio_searched", 0.84).startswith("Close to the paper: 84.0 %")
    assert S.compare("kernel_search.ratio_searched", 0.5).startswith("Lower than the paper: 50.0 % against 85.0 %")
    assert S.compare("shape.cycloid_reduction_pct", 20.0).startswith("Higher than the paper")
    assert "gives no number" in S.compare("cleft.rms_error_mm", 0.4)
    assert S.compare("cleft.rms_error_mm", None, "skipped", "no module").startswith("Not measured: the experiment was skipped: no module")


def test_comparison_table_has_a_row_per_quantity():
    s = valid_summary()
    table = S.comparison_table(s, notes={"cleft.max_error_mm": "Foam phantom."})
    lines = table.strip().splitlines()
    assert len(lines) == 2 + len(S.TABLE_ROWS)
    assert all(line.count("|") == 5 for line in lines)
    assert "< 2.5 mm" in table and "85.0 %" in table and "7.5 %" in table and "< 1.5 mm" in table
    assert "Foam phantom." in table


def test_schema_markdown_lists_every_key():
    text = S.schema_markdown()
    for f in S.FIELDS:
        assert f"`{f.path}`" in text
    assert all(line.count("|") == 5 for line in text.strip().splitlines())
