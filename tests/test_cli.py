"""The palpate command: files written, exit codes, one-line errors."""

import os

import pytest

from palpate.diagrams.exploration.cli import main


def test_demo_writes_plot_and_summary(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "out"), "--duration", "2"]) == 0
    assert (tmp_path / "out" / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (tmp_path / "out" / "summary.txt").read_text()
    assert "ticks run            2000" in summary
    assert "tracking error" in capsys.readouterr().out
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_bad_duration_is_a_one_line_error(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--duration", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "palpate: error: --duration must be in (0, 3600] seconds, got -1.0"


def test_unknown_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bogus"])
    assert exc.value.code == 2
    assert "invalid choice: 'bogus'" in capsys.readouterr().err


# -- bad input: exit 2 with one line naming the field and its range -------------------------


def _one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def test_unknown_option_exits_2_with_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["scan", "--forse", "0.1"])
    assert exc.value.code == 2
    assert _one_line_error(capsys) == "palpate: error: unrecognized arguments: --forse 0.1 (see palpate --help)"


def test_negative_force_names_the_option_and_its_range(tmp_path, capsys):
    assert main(["scan", "--force", "-0.1", "--out", str(tmp_path)]) == 2
    assert _one_line_error(capsys) == "palpate: error: --force must be in (0, 0.15] N, got -0.1"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["scan", "--force", "abc"], "--force must be a number in (0, 0.15] N, got 'abc'"),
    (["scan", "--pattern", "spiral"], "--pattern must be one of raster, cycloid, both, got 'spiral'"),
    (["scan", "--friction", "1.5"], "--friction must be in [0, 1], got 1.5"),
    (["palpate", "--frequencies", "0.8,0.9"],
     "--frequencies must be 3 comma-separated numbers, each in (0, 50] Hz, got '0.8,0.9'"),
    (["palpate", "--amplitude-mm", "0"], "--amplitude-mm must be in (0, 1] mm, got 0.0"),
    (["kernel-search", "--step-min-mm", "1", "--step-max-mm", "3"],
     "--step-max-mm must be --step-min-mm times a power of two (1, 2, 4, ...), got 3 / 1 = 3"),
    (["follow-cleft", "--seed", "-1"], "--seed must be in [0, 4294967295], got -1"),
    (["follow-cleft", "--seed", "1.5"], "--seed must be an integer in [0, 4294967295], got '1.5'"),
    (["reproduce", "--seed", "x"], "--seed must be an integer in [0, 4294967295], got 'x'"),
    (["reproduce", "--workers", "0"], "--workers must be in [1, 256], got 0"),
    (["reproduce", "--only", "shape,bogus"],
     "--only must name experiments among shape, scan_stiffness, fig6, kernel_search, cleft, stability, explore, "
     "active, got 'bogus'"),
    (["explore", "--phantom", "liver"], "--phantom must be one of two-material, kidney-inclusion, got 'liver'"),
    (["explore", "--area-mm", "0,16,0"],
     "--area-mm must be 4 comma-separated numbers, each in [-100, 100] mm, got '0,16,0'"),
    (["explore", "--area-mm", "0,1,0,16"],
     "--area-mm must be x_min,x_max,y_min,y_max with x_max - x_min and y_max - y_min at least 2 mm, got 0,1,0,16"),
    (["explore", "--area-mm", "0,30,0,16"],
     "--area-mm must lie on the two-material phantom, within -4,20,-4,20 mm, got 0,30,0,16"),
    (["explore", "--seed", "-2"], "--seed must be in [0, 4294967295], got -2"),
    (["reproduce", "--dask", "localhost:8786"], "--dask must be a scheduler address like tcp://host:8786, got 'localhost:8786'"),
    (["bench", "--only", "nope"], None),
])
def test_bad_values_are_one_line_errors(argv, message, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path / "o")] if argv[0] not in ("bench",) else argv) == 2
    err = _one_line_error(capsys)
    if message:
        assert err == f"palpate: error: {message}"
    assert not (tmp_path / "o").exists()


def test_missing_config_file(tmp_path, capsys):
    assert main(["follow-cleft", "--config", str(tmp_path / "nope.toml")]) == 2
    assert _one_line_error(capsys) == f"palpate: error: --config: no such file: {tmp_path / 'nope.toml'}"


@pytest.mark.parametrize("text, message", [
    ('force = "high"\n', "force in {cfg} must be a number in (0, 0.15] N, got 'high'"),
    ("force = true\n", "force in {cfg} must be a number in (0, 0.15] N, got True"),
    ("[scan]\nforce = -1\n", "force in {cfg} must be in (0, 0.15] N, got -1.0"),
    ("seed = 1.5\n", "seed in {cfg} must be an integer in [0, 4294967295], got 1.5"),
    ("forse = 0.1\n", "{cfg}: unknown field 'forse' for scan (known: pattern, force, spacing_mm, a_mm, b_mm, "
                      "friction, seed, out; hyphens may replace underscores)"),
    ("spacing-mm = 0\n", "spacing-mm in {cfg} must be in (0, 10] mm, got 0.0"),
    ("spacing-mm = 1.0\nspacing_mm = 2.0\n", "{cfg}: 'spacing-mm' and 'spacing_mm' are the same field; give it once"),
    ("out = 3\n", "out in {cfg} must be a folder name (a string), got 3"),
    ("[scn]\nforce = 0.1\n", "{cfg}: unknown table [scn] (this command reads top-level keys or [scan])"),
    ("force = \n", "--config {cfg}: not valid TOML: "),
])
def test_bad_config_files_name_the_field(tmp_path, capsys, text, message):
    cfg = tmp_path / "palpate.toml"
    cfg.write_text(text)
    assert main(["scan", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert _one_line_error(capsys).startswith("palpate: error: " + message.format(cfg=cfg))


def test_config_values_are_used_and_options_override_them(tmp_path):
    import argparse

    from palpate.diagrams.exploration.cli import COMMAND_PARAMS, resolve_params

    cfg = tmp_path / "all.toml"
    cfg.write_text('[scan]\nforce = 0.05\nfriction = 0.2\n\n[follow-cleft]\nmu_p_mm = 2.0\nphantom = "fissure"\n')
    args = argparse.Namespace(config=cfg, force=None, friction="0.3")
    scan = resolve_params(args, "scan", COMMAND_PARAMS["scan"])
    assert scan["force"] == 0.05 and scan["friction"] == 0.3 and scan["spacing_mm"] == 2.0
    cleft = resolve_params(argparse.Namespace(config=cfg), "follow-cleft", COMMAND_PARAMS["follow-cleft"])
    assert cleft["mu_p_mm"] == 2.0 and cleft["phantom"] == "fissure" and cleft["eps_f"] is None  # module default


def test_an_experiment_whose_entry_point_is_gone_exits_1(tmp_path):
    import subprocess
    import sys

    code = ("import sys\n"
            "import palpate.diagrams.exploration.shape as m\n"
            "del m.shape_scan\n"
            "from palpate.diagrams.exploration.cli import main\n"
            f"sys.exit(main(['scan', '--out', {str(tmp_path)!r}]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("palpate: error: scan failed: ImportError: cannot import name "
                                                   "'shape_scan'"), done.stderr


def test_a_failing_experiment_exits_1_with_one_line(monkeypatch, tmp_path, capsys):
    from palpate.diagrams.exploration import runner as R
    from palpate.diagrams.exploration.experiments import Single

    def explode(params, ctx):
        raise RuntimeError("numerical trouble")

    monkeypatch.setitem(R.SINGLE_RUNS, "palpate", Single("palpate", explode))
    assert main(["palpate", "--out", str(tmp_path)]) == 1
    assert _one_line_error(capsys) == ("palpate: error: palpate failed: RuntimeError: numerical trouble "
                                       "(palpate --debug shows the traceback)")


def test_palpate_command_writes_its_numbers(tmp_path, capsys):
    import json

    assert main(["palpate", "--out", str(tmp_path), "--x-mm", "4", "--y-mm", "12"]) == 0
    record = json.loads((tmp_path / "palpate.json").read_text())
    assert record["params"]["x_mm"] == 4.0 and record["params"]["frequencies"] == [0.8, 0.9, 1.0]
    assert record["values"]["status"] == "ok"
    assert abs(record["values"]["K_nn_n_per_mm"] / record["values"]["true_K_nn_n_per_mm"] - 1) < 0.1
    assert "K_nn" in capsys.readouterr().out


def test_active_search_command_writes_its_numbers_and_figure(tmp_path, capsys):
    import json

    import numpy as np

    from palpate.plants.phantoms import round_inclusion_phantom

    cfg = tmp_path / "active.toml"
    cfg.write_text('[active-search]\nphantom = "round"\nmode = "function"\nrelative_noise = 0.05\n')
    assert main(["active-search", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 0
    record = json.loads((tmp_path / "o" / "active-search.json").read_text())
    assert record["params"] == {"phantom": "round", "mode": "function", "relative_noise": 0.05, "compare": False,
                                "seed": 0}
    v = record["values"]
    phantom = round_inclusion_phantom()
    x0, x1, y0, y1 = phantom.bounds
    gx, gy = np.meshgrid(np.arange(x0, x1 + 5e-4, 1e-3), np.arange(y0, y1 + 5e-4, 1e-3))
    assert v["grid_nodes"] == gx.size == 289
    assert 0 < v["palpated"] < 0.5 * gx.size and v["ratio_palpated"] == v["palpated"] / gx.size
    assert v["misclassified_rate"] <= 0.02 and v["simulated_s"] > 0
    assert (tmp_path / "o" / "active_search.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "palpated" in capsys.readouterr().out


def test_explore_command_writes_its_numbers_and_figure(tmp_path, capsys):
    import json

    cfg = tmp_path / "explore.toml"
    cfg.write_text('[explore]\nphantom = "two-material"\narea_mm = [0.0, 8.0, 4.0, 12.0]\nquick = true\n')
    assert main(["explore", "--config", str(cfg), "--seed", "2", "--out", str(tmp_path / "o")]) == 0
    record = json.loads((tmp_path / "o" / "explore.json").read_text())
    assert record["command"] == "explore"
    assert record["params"] == {"phantom": "two-material", "area_mm": [0.0, 8.0, 4.0, 12.0], "pattern": "cycloid",
                                "quick": True, "seed": 2}
    v = record["values"]
    assert v["area_mm"] == [0.0, 8.0, 4.0, 12.0]
    assert 0.0 <= v["misclassified_rate"] <= 0.05 and v["palpations"] > 10 and v["simulated_s"] > 0
    assert v["stiffness_feature"] is True  # the boundary y = 8 + 3 sin(2 pi x / 16) mm crosses the area
    assert (tmp_path / "o" / "explore.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "explore() on the two-material phantom" in capsys.readouterr().out


def test_bench_lists_the_benchmarks(capsys):
    assert main(["bench", "--list"]) == 0
    names = capsys.readouterr().out.split()
    assert names[0] == "run" and "bench_impedance" in names


# -- robustness: output folders, empty selections, a BOM, the finite check ---------------


@pytest.mark.parametrize("command", [["demo", "--duration", "1"], ["reproduce", "--quick", "--only", "cleft"],
                                     ["palpate"]])
def test_an_out_that_is_a_file_is_a_usage_error(tmp_path, capsys, command):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert main(command + ["--out", str(blocker)]) == 2
    assert "exists and is not a folder" in _one_line_error(capsys)
    assert main(command + ["--out", str(blocker / "below")]) == 2
    assert "cannot write there" in _one_line_error(capsys)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder; the next test covers it")
def test_a_read_only_out_is_a_usage_error(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["demo", "--duration", "1", "--out", str(locked / "out")]) == 2
        assert "cannot write there" in _one_line_error(capsys)
    finally:
        locked.chmod(0o700)


def test_an_unwritable_out_is_refused_even_for_root(tmp_path, capsys, monkeypatch):
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "NamedTemporaryFile", refuse)
    assert main(["demo", "--duration", "1", "--out", str(tmp_path / "out")]) == 2
    assert _one_line_error(capsys) == f"palpate: error: --out {tmp_path / 'out'}: cannot write there (Permission denied)"


@pytest.mark.parametrize("only", [",", " , ", ""])
def test_an_empty_only_is_a_usage_error(tmp_path, capsys, only):
    assert main(["reproduce", "--quick", "--only", only, "--out", str(tmp_path)]) == 2
    assert "--only must name at least one experiment" in _one_line_error(capsys)


def test_a_config_with_a_utf8_bom_is_read(tmp_path):
    from palpate.diagrams.exploration.cli import PALPATE_PARAMS, load_config

    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeffx_mm = 6.0\n[palpate]\ny_mm = 5.0\n".encode("utf-8"))
    assert load_config(path, "palpate", PALPATE_PARAMS) == {"x_mm": 6.0, "y_mm": 5.0}


def test_the_command_turns_the_finite_check_on_and_restores_the_environment(tmp_path, monkeypatch):
    from palpate.diagrams import runtime

    seen = []
    monkeypatch.delenv("PALPATE_CHECK_FINITE", raising=False)
    monkeypatch.setattr("palpate.diagrams.demo.run_demo",
                        lambda out, duration: seen.append(runtime.check_finite_default()) or {"text": ""})
    assert main(["demo", "--duration", "1", "--out", str(tmp_path)]) == 0
    assert seen == [True]
    assert "PALPATE_CHECK_FINITE" not in os.environ


def test_config_keys_take_the_options_spellings_and_out(tmp_path):
    import argparse

    from palpate.diagrams.exploration.cli import COMMAND_PARAMS, resolve_params

    cfg = tmp_path / "scan.toml"
    cfg.write_text('spacing-mm = 1.5\na_mm = 0.5\nout = "runs/scan"\n[scan]\nb-mm = 3.0\n')
    values = resolve_params(argparse.Namespace(config=cfg), "scan", COMMAND_PARAMS["scan"])
    assert values["spacing_mm"] == 1.5 and values["a_mm"] == 0.5 and values["b_mm"] == 3.0
    assert values["out"] == __import__("pathlib").Path("runs/scan")


def test_a_config_that_never_ends_is_refused_after_one_mebibyte(capsys):
    assert main(["scan", "--config", "/dev/zero"]) == 2
    assert _one_line_error(capsys) == "palpate: error: --config /dev/zero: larger than 1 MiB; not a parameter file"


# -- start-up: nothing heavy before a command needs it ---------------------------------------


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["run", "--help"]])
def test_version_and_help_import_no_numba_scipy_matplotlib_or_pandas(argv):
    import subprocess
    import sys

    code = ("import sys\n"
            "from palpate.diagrams.exploration.cli import main\n"
            "try:\n"
            f"    main({argv!r})\n"
            "except SystemExit:\n"
            "    pass\n"
            "print(sorted(m for m in ('numba', 'scipy', 'matplotlib', 'pandas', 'numpy') if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_help_lists_draw_and_run(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "draw" in out and "run a saved diagram" in out


# -- palpate draw and palpate run: a saved diagram without Python -------------------------------


def _saved_loop(tmp_path, fmt="toml"):
    import numpy as np

    from palpate.blocks import PID, MovingAverage, Sine, StateSpace
    from palpate.diagrams import Diagram

    from .loops import feedback_loop

    two = np.eye(2)
    d = feedback_loop(Diagram(dt=1e-3, name="loop"), ("ref", Sine(amplitude=[0.01, 0.02], frequency=1.0)), {
        "pid": PID(kp=200.0, ki=5000.0, kd=15.0, derivative_filter=200.0, upper=float("inf")),
        "plant": StateSpace(np.kron(two, [[0, 1], [-200, -4]]), np.kron(two, [[0], [2]]), np.kron(two, [[1, 0]]),
                            np.zeros((2, 2)), method="zoh"),
        "filt": MovingAverage(40),
    })
    d.export_output("position", "plant.y")
    return d, d.save(tmp_path / f"loop.{fmt}")


def test_run_writes_what_the_same_diagram_gives_in_python(tmp_path, capsys):
    import numpy as np

    from palpate.diagrams import Diagram

    d, path = _saved_loop(tmp_path)
    out = tmp_path / "results.csv"
    assert main(["run", str(path), "--steps", "300", "--log", "plant.y,pid.y", "--set", "pid.kp=150",
                 "--set", "ref.amplitude=[0.02, -0.01]", "--out", str(out)]) == 0
    assert f"wrote {out}: 300 samples of plant.y, pid.y" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0] == "t,plant.y[0],plant.y[1],pid.y[0],pid.y[1]"
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    sim = Diagram.load(path).compile(log=["plant.y", "pid.y"])
    sim.set_param("pid.kp", 150.0)
    sim.set_param("ref.amplitude", np.array([0.02, -0.01]))
    res = sim.run(steps=300, progress=False)
    assert table[:, 0].tolist() == res.t.tolist()
    assert table[:, 1:3].tobytes() == res["plant.y"].tobytes() and table[:, 3:].tobytes() == res["pid.y"].tobytes()

    npz = tmp_path / "results.npz"
    assert main(["run", str(path), "--duration", "0.2", "--out", str(npz)]) == 0  # logs the exported output
    with np.load(npz) as data:
        assert sorted(data.files) == ["position", "t"] and data["position"].shape == (200, 2)
        plain = Diagram.load(path).compile().run(duration=0.2, progress=False)
        assert data["position"].tobytes() == plain["position"].tobytes()


def test_run_takes_a_parameter_file(tmp_path):
    import numpy as np

    from palpate.diagrams import Diagram

    d, path = _saved_loop(tmp_path, "json")
    tuned = d.compile()
    tuned.set_param("pid.kd", 7.5)
    params = tuned.save_params(tmp_path / "tuned.json")
    out = tmp_path / "r.npz"
    assert main(["run", str(path), "--steps", "100", "--params", str(params), "--out", str(out)]) == 0
    with np.load(out) as data:
        assert data["position"].tobytes() == tuned.run(steps=100, progress=False)["position"].tobytes()


@pytest.mark.parametrize("argv, message", [
    (["--steps", "10", "--set", "pid.kp", "--out", "r.csv"], "--set must be BLOCK.PARAM=VALUE"),
    (["--steps", "10", "--set", "pid.kq=1", "--out", "r.csv"], "--set: block 'pid' has no parameter 'kq'"),
    (["--steps", "10", "--set", "pid.kp=abc", "--out", "r.csv"], "--set pid.kp must be a number or a list"),
    (["--steps", "10", "--set", "ref.amplitude=[1,2,3]", "--out", "r.csv"], "--set: "),
    (["--steps", "0", "--out", "r.csv"], "--steps must be in [1, 1000000000000], got 0"),
    (["--steps", "10", "--out", "r.txt"], "--out must end in .csv or .npz"),
    (["--steps", "10", "--log", "nope.y", "--out", "r.csv"], "unknown signal 'nope.y'"),
])
def test_run_refuses_bad_arguments_in_one_line(tmp_path, capsys, argv, message):
    _, path = _saved_loop(tmp_path)
    assert main(["run", str(path)] + [str(tmp_path / a) if a.startswith("r.") else a for a in argv]) == 2
    assert message in _one_line_error(capsys)
    assert not (tmp_path / "r.csv").exists()


def test_run_and_draw_refuse_a_file_that_is_not_a_diagram(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "something-else"\nversion = 1\n')
    assert main(["run", str(bad), "--steps", "1", "--out", str(tmp_path / "r.csv")]) == 2
    assert "not a palpate diagram" in _one_line_error(capsys)
    assert main(["draw", str(tmp_path / "missing.json")]) == 2
    assert "no such file" in _one_line_error(capsys)


def test_draw_writes_the_picture(tmp_path, capsys):
    _, path = _saved_loop(tmp_path)
    assert main(["draw", str(path), "-o", str(tmp_path / "loop.svg"), "--engine", "matplotlib"]) == 0
    assert "<svg" in (tmp_path / "loop.svg").read_text()
    assert main(["draw", str(path), "--engine", "matplotlib"]) == 0  # default: beside the file
    assert (tmp_path / "loop.svg").exists()


def test_run_keeps_the_samples_before_a_blow_up(tmp_path, capsys):
    from palpate.blocks import Gain, UnitDelay
    from palpate.diagrams import Diagram

    d = Diagram(dt=1e-3, name="unstable")
    d.add("k", Gain(1e10))
    d.add("z", UnitDelay(initial=1.0, width=1))
    d.connect("k.y", "z.u")
    d.connect("z.y", "k.u")
    path = d.save(tmp_path / "unstable.json")
    out = tmp_path / "r.csv"
    assert main(["run", str(path), "--steps", "100", "--log", "z.y", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    rows = out.read_text().splitlines()
    assert f"wrote {out}: the {len(rows) - 1} samples before the run stopped" in err and "run failed" in err
    assert rows[0] == "t,z.y[0]" and rows[1] == "0.0,1.0" and rows[2] == "0.001,10000000000.0"
    assert 2 < len(rows) - 1 < 100


def test_run_finds_a_users_block_in_the_current_folder(tmp_path, monkeypatch, capsys):
    import subprocess
    import sys

    (tmp_path / "my_blocks.py").write_text(
        "from palpate.blocks import Gain\n\n\n"
        "class Doubled(Gain):\n"
        "    def __init__(self, k, **kw):\n"
        "        super().__init__(2.0 * k, **kw)\n")
    build = ("import sys; sys.path.insert(0, '.')\n"
             "from my_blocks import Doubled\n"
             "from palpate.blocks import Constant\n"
             "from palpate.diagrams import Diagram\n"
             "d = Diagram(dt=1e-3)\n"
             "d.add('c', Constant(1.5))\n"
             "d.add('g', Doubled(3.0))\n"
             "d.connect('c.y', 'g.u')\n"
             "d.save('mine.toml')\n")
    subprocess.run([sys.executable, "-c", build], cwd=tmp_path, check=True, timeout=120)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert main(["run", "mine.toml", "--steps", "3", "--log", "g.y", "--out", "r.csv"]) == 0
    assert (tmp_path / "r.csv").read_text().splitlines()[1:] == ["0.0,9.0", "0.001,9.0", "0.002,9.0"]


def test_run_names_a_bad_parameter_file_and_an_unwritable_out(tmp_path, capsys):
    import json

    _, path = _saved_loop(tmp_path)
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"pid.kq": [1.0]}))
    assert main(["run", str(path), "--steps", "5", "--params", str(params), "--out", str(tmp_path / "r.csv")]) == 2
    assert _one_line_error(capsys).startswith(f"palpate: error: --params {params}: unknown parameters ['pid.kq']")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", str(path), "--steps", "5", "--out", str(blocker / "r.csv")]) == 2
    assert "exists and is not a folder" in _one_line_error(capsys)


def test_a_reader_that_went_away_ends_the_command_quietly():
    """``palpate blocks | head``: a closed pipe is no error to report (exit 141, as SIGPIPE would give)."""
    import subprocess
    import sys
    from pathlib import Path

    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the command writes anything
    try:
        done = subprocess.run([str(Path(sys.executable).parent / "palpate"), "blocks"], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert done.returncode == 141 and done.stderr == ""
