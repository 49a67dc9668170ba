"""Gain files (what delta tune writes, what delta run / delta sweep --gains read)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delta_control.controllers.gain_file import GainFile, load_gain_file, parse_gain_file
from delta_description.errors import ParameterError


def test_round_trip_keeps_the_gains(tmp_path: Path) -> None:
    gf = GainFile("pid", {"kp": 23.5, "ki": 140.0, "kd": 0.62}, {"scenario": "thesis-step10", "cost": "itae"})
    path = tmp_path / "g.yaml"
    path.write_text(gf.to_yaml("delta tune thesis-step10 ..."), encoding="utf-8")
    back = load_gain_file(path)
    assert back.controller == "pid" and back.gains == {"kp": 23.5, "ki": 140.0, "kd": 0.62}
    assert back.tuned["scenario"] == "thesis-step10"
    assert parse_gain_file("controller: mpc\ngains: {horizon: 30.0}\n").gains == {"horizon": 30}


@pytest.mark.parametrize(("text", "match"), [
    ("controller: pid\ngains: {kq: 1}\n", "controller pid has no gain 'kq'"),
    ("controller: lqr\ngains: {kp: 1}\n", "unknown controller 'lqr'"),
    ("controller: pid\ngains: {kp: -1}\n", "gain kp must be >= 0, got -1"),
    ("controller: pid\ngains: {n: 0}\n", "gain n must be > 0"),
    ("controller: pid\ngains: {kp: .nan}\n", "gain kp must be finite"),
    ("controller: mpc\ngains: {horizon: 2.5}\n", "gain horizon must be an integer"),
    ("controller: pid\n", "'gains' must be a non-empty mapping"),
    ("controller: pid\ngains: {kp: 1}\nextra: 1\n", r"unknown key\(s\) \['extra'\]"),
])
def test_bad_gain_files_are_refused(text: str, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        parse_gain_file(text, "g.yaml")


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
