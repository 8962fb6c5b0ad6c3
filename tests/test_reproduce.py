"""``palpate reproduce``: the files it writes, failed, missing and interrupted experiments, the Dask path."""

import json
import subprocess
import sys

import pytest

from palpate.diagrams.exploration import runner as R
from palpate.diagrams.exploration import summary as S
from palpate.diagrams.exploration.experiments import Experiment, ExperimentResult, save_png_atomically
from palpate.diagrams.exploration.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def _check_output_folder(out, summary):
    """Every file the summary names exists, whole, and nothing half-written is left."""
    meta = summary["meta"]
    for info in meta["experiments"].values():
        for name in info["figures"]:
            assert (out / name).read_bytes()[:8] == PNG, name
    report = (out / "report.md").read_text()
    assert "## The paper's numbers beside this run's" in report
    for path, label in S.TABLE_ROWS:
        assert label in report
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "temporary files left"


def test_reproduce_quick_writes_every_file_with_the_schema(tmp_path, capsys):
    """The system test CI runs: every experiment, at --quick size."""
    out = tmp_path / "run"
    code = main(["reproduce", "--quick", "--out", str(out), "--seed", "1"])
    summary = S.load_summary(out / "summary.json")  # validates against the schema
    meta = summary["meta"]
    statuses = {k: v["status"] for k, v in meta["experiments"].items()}
    failed = {k: v["reason"] for k, v in meta["experiments"].items() if v["status"] == "failed"}
    assert code == 0, failed
    assert set(statuses) == {e.key for e in R.EXPERIMENTS}
    for key, info in meta["experiments"].items():
        assert info["status"] == "ok", (key, info)
        assert info["figures"], f"{key} wrote no figure"
    assert meta["seed"] == 1 and meta["quick"] is True and meta["wall_time_s"] > 0
    for f in S.FIELDS:
        if statuses.get(f.experiment) == "ok" and not f.nullable_when_ok:
            assert isinstance(S.get(summary, f.path), float), f.path
    _check_output_folder(out, summary)
    assert "wrote" in capsys.readouterr().out


# -- the orchestration, with small made-up experiments ------------------------------------


def square_study(x, seed=0):
    return {"y": x * x + seed}


def _ok_run(ctx):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = ctx.sweep(square_study, [{"x": 1.0}, {"x": 2.0}], ctx.seeds(2))
    fig, ax = plt.subplots()
    ax.plot([r["y"] for r in res.values])
    ax.set_xlabel("x [mm]")
    ctx.figure(fig, "fig_ok.png")
    return ExperimentResult(values={"cleft.max_error_mm": 1.0, "cleft.rms_error_mm": 0.5},
                              details={"ys": [r["y"] for r in res.values]}, notes={"cleft.max_error_mm": "Made up."},
                              text="An experiment that works.")


def _failing_run(ctx):
    raise RuntimeError("the solver diverged\nsecond line")


def _interrupted_run(ctx):
    raise KeyboardInterrupt


def _missing_entry_point_run(ctx):
    from palpate.diagrams.exploration.shape import shape_scan_renamed  # noqa: F401


def _bad_numbers_run(ctx):
    return ExperimentResult(values={"kernel_search.ratio_searched": 1.7, "kernel_search.misclassified_rate": 0.1})


def _exp(key, run):
    return Experiment(key, f"The {key} experiment", run, 1.0, 2.0)


def test_a_failed_experiment_is_recorded_and_the_others_still_run(tmp_path):
    exps = [_exp("shape", _failing_run), _exp("cleft", _ok_run),
            _exp("stability", _missing_entry_point_run),
            _exp("kernel_search", _bad_numbers_run)]
    run = R.reproduce(tmp_path, quick=True, seed=5, workers=1, experiments=exps, progress=False, log=lambda s: None)
    assert run.exit_code == 1
    summary = S.load_summary(tmp_path / "summary.json")
    info = summary["meta"]["experiments"]
    assert info["shape"]["status"] == "failed"
    assert info["shape"]["reason"] == "RuntimeError: the solver diverged"
    assert info["cleft"]["status"] == "ok" and info["cleft"]["figures"] == ["fig_ok.png"]
    assert summary["cleft"]["max_error_mm"] == 1.0 and summary["cleft"]["ys"] == [6.0, 7.0, 9.0, 10.0]
    assert info["stability"]["status"] == "failed"
    assert info["stability"]["reason"].startswith("ImportError: cannot import name 'shape_scan_renamed'")
    assert info["kernel_search"]["status"] == "failed"
    assert "kernel_search.ratio_searched = 1.7 is outside [0, 1]" in info["kernel_search"]["reason"]
    assert summary["kernel_search"]["ratio_searched"] is None
    assert summary["shape"]["raster"]["max_error_mm"] is None
    report = (tmp_path / "report.md").read_text()
    assert "RuntimeError: the solver diverged" in report and "Traceback" in report
    assert "Within the paper's bound: 1 mm against under 1.5 mm. Made up." in report
    assert "An experiment that works." in report
    _check_output_folder(tmp_path, summary)


def test_ctrl_c_keeps_what_finished(tmp_path):
    exps = [_exp("cleft", _ok_run), _exp("shape", _interrupted_run), _exp("stability", _ok_run)]
    run = R.reproduce(tmp_path, seed=0, workers=1, experiments=exps, progress=False, log=lambda s: None)
    assert run.exit_code == 130
    summary = S.load_summary(tmp_path / "summary.json")
    statuses = {k: v["status"] for k, v in summary["meta"]["experiments"].items()}
    assert statuses == {"cleft": "ok", "shape": "interrupted", "stability": "not_run"}
    assert summary["cleft"]["rms_error_mm"] == 0.5
    assert (tmp_path / "fig_ok.png").read_bytes()[:8] == PNG
    assert "interrupted" in (tmp_path / "report.md").read_text()


def test_the_summary_is_rewritten_after_each_experiment(tmp_path):
    seen = []

    def peek(ctx):
        seen.append(json.loads((tmp_path / "summary.json").read_text())["meta"]["experiments"]["cleft"]["status"])
        return ExperimentResult(values={"stability.critical_stiffness_n_per_mm": None})

    exps = [_exp("cleft", _ok_run), _exp("stability", peek)]
    assert R.reproduce(tmp_path, workers=1, experiments=exps, progress=False, log=lambda s: None).exit_code == 0
    assert seen == ["ok"]


RENAME = """
import sys
import importlib
m = importlib.import_module("palpate.diagrams.exploration.{module}")
setattr(m, "{name}_renamed", getattr(m, "{name}"))
delattr(m, "{name}")
from palpate.diagrams.exploration.cli import main
sys.exit(main({argv!r}))
"""


@pytest.mark.parametrize("module, name", [("shape", "shape_scan"), ("force_stability", "critical_stiffness"),
                                          ("pipeline", "explore_phantom"), ("kernel", "fig6_study")])
def test_a_renamed_entry_point_fails_reproduce(tmp_path, module, name):
    """The registry is plain imports: an experiment whose function is gone is an error, never a skip."""
    out = tmp_path / "run"
    argv = ["reproduce", "--quick", "--out", str(out)]
    done = subprocess.run([sys.executable, "-c", RENAME.format(module=module, name=name, argv=argv)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    assert f"cannot import name '{name}'" in done.stderr
    assert not (out / "summary.json").exists() or "skipped" not in (out / "summary.json").read_text()


def test_a_figure_that_fails_to_save_leaves_no_file(tmp_path):
    class Broken:
        def savefig(self, fh, **kw):
            fh.write(b"\x89PNG half")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        save_png_atomically(Broken(), tmp_path / "fig.png")
    assert list(tmp_path.iterdir()) == []


def test_every_experiment_has_a_plan_within_the_quick_budget():
    keys = [e.key for e in R.EXPERIMENTS]
    assert len(keys) == len(set(keys))
    assert {f.experiment for f in S.FIELDS} <= set(keys)
    assert sum(e.quick_budget_s for e in R.EXPERIMENTS) <= R.QUICK_BUDGET_S
    assert R.expected_full_time_s() > sum(e.quick_budget_s for e in R.EXPERIMENTS)


def test_reproduce_on_a_dask_cluster_gives_the_local_numbers(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = tmp_path / "local"
    assert main(["reproduce", "--quick", "--only", "fig6", "--out", str(local)]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  dashboard_address=None) as cluster:
        remote = tmp_path / "dask"
        assert main(["reproduce", "--quick", "--only", "fig6", "--out", str(remote),
                     "--dask", cluster.scheduler_address]) == 0
    a, b = (S.load_summary(p / "summary.json") for p in (local, remote))
    assert b["meta"]["backend"] == f"dask ({cluster.scheduler_address})"
    assert a["fig6"]["rows"] == b["fig6"]["rows"] and len(a["fig6"]["rows"]) > 10
