"""The palpate command: files written, exit codes, one-line errors."""

import pytest

from diagrams.cli import main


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
