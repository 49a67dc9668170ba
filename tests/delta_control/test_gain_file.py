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


def test_the_controller_node_builds_its_controller_from_a_gain_file(tmp_path: Path) -> None:
    """The ROS path (controller node parameters -> delta_control.loop.build_controller) loads the
    file as `delta run --gains` does; a file for another controller is refused, naming both."""
    import numpy as np

    from delta_control.loop import build_controller
    from delta_description.ros.params import load_defaults

    path = tmp_path / "ctc.yaml"
    path.write_text(GainFile("ctc", {"kp": 900.0, "kd": 60.0}).to_yaml(), encoding="utf-8")
    p = {**load_defaults("delta_control", "controller_node"), "controller": "ctc", "actuation": "torque",
         "robot": "thesis_delta", "model_error": 0.0, "scenario": "", "scenario_short": False,
         "initial_position_rad": [0.5, 0.5, 0.5], "gains_file": str(path)}
    controller, _ = build_controller(p, 1e-3)
    np.testing.assert_array_equal(controller.kp, [900.0] * 3)
    np.testing.assert_array_equal(controller.kd, [60.0] * 3)
    with pytest.raises(ParameterError, match=r"holds ctc gains, but the controller is pid"):
        build_controller({**p, "controller": "pid"}, 1e-3)
