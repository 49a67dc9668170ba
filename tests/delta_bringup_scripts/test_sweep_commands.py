"""delta sweep / delta tune / delta run --gains from the command line (in-process, cli.main)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delta_control.controllers.gain_file import GainFile, load_gain_file


def test_cli_refusals_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from delta_bringup_scripts.cli import main

    assert main(["sweep", "thesis-step10", "--controller", "pid", "--vary", "kp=5:1:3", "--out", str(tmp_path)]) == 2
    assert "kp: reversed range '5:1:3'" in capsys.readouterr().err
    assert main(["tune", "thesis-step10", "--controller", "pid", "--budget", "0"]) == 2
    assert "--budget must be an integer >= 1" in capsys.readouterr().err


def test_delta_run_loads_a_gain_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from delta_bringup_scripts.cli import main

    table_5_6 = tmp_path / "t56.yaml"
    table_5_6.write_text(GainFile("pid", {"kp": 15.0, "ki": 90.0, "kd": 0.5, "n": 2000.0}).to_yaml(), encoding="utf-8")
    base = ["run", "thesis-step10", "--controller", "pid", "--short"]
    assert main([*base, "--json", str(tmp_path / "a.json")]) == 0
    assert main([*base, "--gains", str(table_5_6), "--json", str(tmp_path / "b.json")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())["metrics"]
    b = json.loads((tmp_path / "b.json").read_text())["metrics"]
    assert a == b  # the file spells out the preset: the same run
    assert main(["run", "thesis-step10", "--controller", "ctc", "--gains", str(table_5_6)]) == 2
    assert "holds pid gains, but --controller is ctc" in capsys.readouterr().err


def test_sweep_and_tune_commands_write_their_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from delta_bringup_scripts.cli import main

    out = tmp_path / "sweep"
    assert main(["sweep", "thesis-step10", "--controller", "pid", "--vary", "kp=10,20", "--short", "--workers", "1",
                 "--no-plots", "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "2/2 points (ok 2)" in text.out and "[" in text.err  # the summary; the progress bar on stderr
    assert (out / "sweep.csv").read_text().splitlines()[0].startswith("index,kp,status,reason,cost.rms")
    gains = tmp_path / "g.yaml"
    # Budget 1: the thesis gains alone are evaluated and written back as the best.
    assert main(["tune", "thesis-step10", "--controller", "pid", "--cost", "itae", "--budget", "1", "--short",
                 "--workers", "1", "--out", str(gains)]) == 0
    assert "controller: pid" in capsys.readouterr().out
    best = GainFile("pid", {"kp": 15.0, "ki": 90.0, "kd": 0.5, "n": 2000.0})
    loaded = load_gain_file(gains)
    assert loaded.gains == best.gains and loaded.tuned["evaluations"] == 1
    assert len(gains.with_suffix(".history.csv").read_text().splitlines()) == 2
