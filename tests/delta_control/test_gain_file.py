"""Gain files (what delta tune writes, what delta run / delta sweep --gains read)."""

from __future__ import annotations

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
