"""run_scenario's sweep knobs: measurement delay, plant-only friction scale, PID gain overrides.

Short step scenarios (0.45 s, 451 periods at 1 kHz); every check is exact (bit-identical
arrays or a shift by whole periods), as the loop is deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest

from delta_control.scenarios import run_scenario
from delta_description import Robot
from delta_description.errors import ParameterError


def test_delay_hands_the_controller_the_reading_d_periods_old(thesis_robot: Robot) -> None:
    d = 3
    r = run_scenario("thesis-step10", "pid", thesis_robot, short=True, encoder_quantization=False,
                     measurement_delay_steps=d)
    log = r.log
    # Without quantization a reading is the true angle at its period; the first d periods see the start.
    np.testing.assert_array_equal(log.theta_measured[d:], log.theta_true[:-d])
    np.testing.assert_array_equal(log.theta_measured[:d], np.repeat(log.theta_true[:1], d, axis=0))
    assert r.config["measurement_delay_steps"] == d
    undelayed = run_scenario("thesis-step10", "pid", thesis_robot, short=True, encoder_quantization=False)
    np.testing.assert_array_equal(undelayed.log.theta_measured, undelayed.log.theta_true)


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_bad_delay_is_refused(thesis_robot: Robot, bad: object) -> None:
    with pytest.raises(ParameterError, match="measurement_delay_steps"):
        run_scenario("thesis-step10", "pid", thesis_robot, short=True, measurement_delay_steps=bad)  # type: ignore[arg-type]


def test_friction_scale_changes_the_plant_only(thesis_robot: Robot) -> None:
    nominal = run_scenario("thesis-step10", "ctc", thesis_robot, short=True)
    same = run_scenario("thesis-step10", "ctc", thesis_robot, short=True, friction_scale=1.0)
    np.testing.assert_array_equal(nominal.log.theta_true, same.log.theta_true)
    # Ten times the friction the controller's model compensates: the observer has to absorb the rest,
    # the first command is identical (same model, same first reading), the motion is not.
    heavy = run_scenario("thesis-step10", "ctc", thesis_robot, short=True, friction_scale=10.0)
    np.testing.assert_array_equal(heavy.log.command[0], nominal.log.command[0])
    assert not np.array_equal(heavy.log.theta_true, nominal.log.theta_true)
    with pytest.raises(ParameterError, match="friction scale"):
        run_scenario("thesis-step10", "ctc", thesis_robot, short=True, friction_scale=-0.5)


def test_pid_gain_overrides_replace_the_preset(thesis_robot: Robot) -> None:
    preset = run_scenario("thesis-step10", "pid", thesis_robot, short=True)  # table 5.6
    spelled = run_scenario("thesis-step10", "pid", thesis_robot, short=True,
                           controller_options={"kp": 15.0, "ki": 90.0, "kd": 0.5, "n": 2000.0})
    np.testing.assert_array_equal(preset.log.command, spelled.log.command)
    stiffer = run_scenario("thesis-step10", "pid", thesis_robot, short=True, controller_options={"kp": 30.0})
    assert not np.array_equal(preset.log.command, stiffer.log.command)
