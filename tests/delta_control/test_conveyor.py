"""Picking from a moving belt: the intercept meets the item, skips say why, bad belts are refused,
and the closed loop follows the item during the pick dwell."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delta_control.conveyor import (
    Belt,
    ConveyorPicker,
    Item,
    PickSettings,
    SkippedItem,
    belt_velocity,
    schedule_picks,
    seeded_items,
)
from delta_control.scenarios import run_scenario
from delta_control.trajectory.online import CartesianState, RuckigTrajectory
from delta_description import ParameterError, Robot
from delta_kinematics import DeltaKinematics
from delta_sim import DeltaDynamics

DT = 1e-3
Z = -0.75  # belt surface, m (below the thesis robot's 20 deg pose)


def picker(robot: Robot, speed: float = 0.2) -> tuple[ConveyorPicker, Belt]:
    kin = DeltaKinematics.from_robot(robot)
    belt = Belt(origin=(-0.35, -0.08, Z), direction=(1.0, 0.0, 0.0), speed_m_s=speed)
    return ConveyorPicker(robot, kin, DT, belt.velocity(robot), PickSettings((-0.15, 0.1, Z + 0.03)),
                          DeltaDynamics(robot)), belt


def test_intercept_meets_the_item_at_its_velocity_and_follows_it(thesis_robot: Robot) -> None:
    pk, belt = picker(thesis_robot)
    v = belt.velocity(thesis_robot)
    item = Item(0, np.array([-0.3, -0.1, Z]), 0.4)
    pick = pk.plan_pick(item, t_start_s=0.5)
    s = pick.samples
    t_abs = pick.t_start_s + s.t
    # at the meeting: hover above the item, at the belt velocity, no acceleration (exact: ruckig's
    # target state; 1e-9 m / 1e-9 m/s is its numerical accuracy)
    p_meet, v_meet, a_meet = pick.trajectory.evaluate(pick.t_meet_s - pick.t_start_s)
    np.testing.assert_allclose(p_meet[0], item.at(pick.t_meet_s, v)[0] + [0, 0, pk.settings.hover_m], atol=1e-9)
    np.testing.assert_allclose(v_meet[0], v, atol=1e-9)
    np.testing.assert_allclose(a_meet[0], 0.0, atol=1e-9)
    # during the dwell the set-point is the item (on the control grid)
    d0, d1 = pick.dwell_s
    on = (t_abs >= d0) & (t_abs <= d1)
    assert on.sum() >= 99
    np.testing.assert_allclose(s.cartesian_position[on], item.at(t_abs[on], v), atol=1e-12)
    np.testing.assert_allclose(s.cartesian_velocity[on], np.tile(v, (int(on.sum()), 1)), atol=1e-12)
    # time-optimal: with no wait, meeting 5 ms earlier is out of reach of the same box
    assert pick.wait_s == 0.0
    intercept = pick.trajectory.pieces[0]
    assert isinstance(intercept, RuckigTrajectory)
    box = intercept.limits
    earlier = pick.t_meet_s - 0.005
    target = CartesianState(item.at(earlier, v)[0] + [0, 0, 0.025], v, np.zeros(3))
    assert RuckigTrajectory(CartesianState.at_rest(pk.place), target, box).duration > earlier - pick.t_start_s
    # ends at rest at the place point
    np.testing.assert_allclose(s.cartesian_position[-1], pk.place, atol=1e-9)
    np.testing.assert_allclose(s.cartesian_velocity[-1], 0.0, atol=1e-9)


def test_items_that_cannot_be_picked_are_skipped_with_the_reason(thesis_robot: Robot) -> None:
    pk, belt = picker(thesis_robot)
    with pytest.raises(SkippedItem, match=r"outside the reachable belt zone"):
        pk.plan_pick(Item(1, np.array([-0.3, 1.5, Z]), 0.0), 0.0)  # 1.5 m beside the robot
    # downstream, about to leave the reachable stretch: the earliest meeting is too late
    _, t_out = pk.reach_window(Item(2, np.array([-0.3, -0.08, Z]), 0.0), 0.0)
    late = Item(3, np.array([-0.3, -0.08, Z]) + belt.velocity(thesis_robot) * (t_out - 0.6), 0.0)
    with pytest.raises(SkippedItem, match=r"cannot be reached in time: the earliest meeting is at t = "):
        pk.plan_pick(late, 0.0)
    # items every 0.2 s: the robot (about 1.2 s per pick) misses some, each with its reason; those
    # an idle robot would have reached are counted as reachable misses
    sched = schedule_picks(pk, seeded_items(belt, 4, 0.2, seed=3))
    assert len(sched.picks) + len(sched.missed) == 4
    assert sched.missed and all("cannot be reached in time" in why for _, why, _ in sched.missed)
    assert all(reachable for _, _, reachable in sched.missed)


@pytest.mark.parametrize(("speed", "words"), [
    (math.nan, "must be finite"), (math.inf, "must be finite"), (-0.1, "negative: it must be >= 0"),
    (0.8, "exceeds the limit 0.5 m/s"),
])
def test_bad_belt_speeds_are_refused_with_value_and_limit(thesis_robot: Robot, speed: float, words: str) -> None:
    with pytest.raises(ParameterError, match=words):
        belt_velocity((1.0, 0.0, 0.0), speed, thesis_robot)
    with pytest.raises(ParameterError):
        Belt((0.0, 0.0, Z), (1.0, 0.0, 0.0), speed).velocity(thesis_robot)
    with pytest.raises(ParameterError, match="horizontal"):
        belt_velocity((1.0, 0.0, 0.5), 0.2, thesis_robot)


def test_closed_loop_conveyor_short_meets_the_dwell_target_with_ctc(thesis_robot: Robot) -> None:
    # Issue target: at 0.2 m/s on thesis_delta the tool stays within 0.1 mm of the item during the
    # pick dwell with computed torque control, and no reachable item is missed.
    res = run_scenario("conveyor", "ctc", thesis_robot, short=True)
    c = res.metrics["conveyor"]
    assert c["picks"] == 3 and c["missed_reachable_items"] == 0 and c["missed_items"] == 0
    assert c["dwell_samples"] >= 3 * 100
    assert c["dwell_error_max_m"] <= 1e-4
    assert c["dwell_error_rms_m"] <= 1e-4
    assert res.metrics["torque_limit_violation_nm"] == 0.0
    assert c["picks_per_min"] > 30.0
