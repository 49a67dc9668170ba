"""Jerk-limited online trajectories (ruckig): re-targeting while moving, the fastest stop.

Tolerances come from the tick and the bounds: between two control ticks (dt = 1 ms) a
trajectory whose jerk is at most j changes its acceleration by at most j dt, its velocity by at
most |a|max dt + j dt^2 / 2 and its position by at most |v|max dt + |a|max dt^2 / 2. A step at the
switch larger than that would be a discontinuity; 1e-9 relative slack covers rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from delta_control.sequencer import MotionSequencer, MotionSettings, Segment
from delta_control.trajectory.online import CartesianLimits, CartesianState, OnlinePlanner, RuckigTrajectory
from delta_description import InputError, Robot, UnreachableError
from delta_kinematics import DeltaKinematics
from delta_sim import DeltaDynamics

DT = 1e-3


def make(robot: Robot) -> tuple[MotionSequencer, np.ndarray]:
    kin = DeltaKinematics.from_robot(robot)
    home = kin.forward(np.full(3, 0.5))
    settings = MotionSettings(home_position=tuple(home), circle_center=tuple(home + [0.0, 0.0, -0.05]),
                              pick_position=tuple(home + [-0.15, 0.0, -0.05]))
    return MotionSequencer(robot, kin, DT, settings, home, DeltaDynamics(robot)), home


def stream(seq: MotionSequencer, ticks: range, events: dict[int, object]) -> np.ndarray:
    """Row k: position, velocity, acceleration of the set-point at tick k, sampled tick by tick as
    the node does; ``events[k]`` is called with ``k`` as the newest published tick (before tick
    k + 1 is sampled)."""
    rows = []
    for k in ticks:
        if k - 1 in events:
            events[k - 1](k - 1)  # type: ignore[operator]
        p, v, a = seq.setpoints(k)
        rows.append(np.concatenate([p[0], v[0], a[0]]))
    return np.array(rows)


def assert_continuous(x: np.ndarray, k: int, jerk: float) -> None:
    """No step at row ``k`` (the first sample after a switch) beyond what bounded jerk allows."""
    p, v, a = x[:, :3], x[:, 3:6], x[:, 6:]
    vmax = np.abs(v[k - 1:k + 1]).max()
    amax = np.abs(a[k - 1:k + 1]).max()
    slack = 1.0 + 1e-9
    assert np.abs(a[k] - a[k - 1]).max() <= jerk * DT * slack
    assert np.abs(v[k] - v[k - 1]).max() <= (amax * DT + 0.5 * jerk * DT**2) * slack
    assert np.abs(p[k] - p[k - 1]).max() <= (vmax * DT + 0.5 * amax * DT**2) * slack


def test_ruckig_trajectory_starts_in_the_state_and_keeps_its_bounds(thesis_robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(thesis_robot)
    p0 = kin.forward(np.full(3, 0.4))
    start = CartesianState(p0, np.array([0.4, -0.2, 0.1]), np.array([3.0, 1.0, -2.0]))
    box = CartesianLimits(0.8, 8.0, 400.0)
    goal = p0 + [-0.1, 0.08, -0.05]
    traj = RuckigTrajectory(start, CartesianState.at_rest(goal), box)
    p, v, a = traj.evaluate(np.linspace(0.0, traj.duration, 4001))
    np.testing.assert_allclose(p[0], start.position, atol=1e-12)
    np.testing.assert_allclose(v[0], start.velocity, atol=1e-12)
    np.testing.assert_allclose(a[0], start.acceleration, atol=1e-12)
    np.testing.assert_allclose(p[-1], goal, atol=1e-9)
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-9)
    assert np.abs(v).max() <= 0.8 * (1 + 1e-9) and np.abs(a).max() <= 8.0 * (1 + 1e-9)
    h = traj.duration / 4000
    assert np.abs(np.diff(a, axis=0)).max() <= 400.0 * h * (1 + 1e-6)  # |jerk| <= 400 m/s^3


def test_online_plan_respects_the_joint_limits_and_refuses_a_bad_goal(thesis_robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(thesis_robot)
    planner = OnlinePlanner(thesis_robot, kin, DT, DeltaDynamics(thesis_robot))
    p0 = kin.forward(np.full(3, 0.35))
    res = planner.plan(CartesianState(p0, np.array([0.5, 0.0, 0.1]), np.array([2.0, -1.0, 0.0])),
                       p0 + [-0.1, 0.1, -0.05])
    lim = thesis_robot.limits
    assert res.report.peak_torque_nm is not None and res.report.peak_torque_nm <= lim.torque_limit_nm
    assert res.report.peak_joint_speed_rad_s <= lim.joint_speed_max_rad_s
    # torque-bound: the iteration ends within 10 % of the limit (the box is not needlessly small)
    assert res.report.peak_torque_nm >= 0.9 * lim.torque_limit_nm
    with pytest.raises(InputError, match="goal velocity"):
        planner.plan(CartesianState.at_rest(p0), p0, goal_velocity=(np.nan, 0.0, 0.0))


def test_preempting_goal_switches_continuously_and_arrives(thesis_robot: Robot) -> None:
    seq, home = make(thesis_robot)
    seq.submit_goal(home + [0.15, 0.0, 0.0], k_now=0)
    seq.submit_goal(home + [0.15, 0.1, 0.0], k_now=0)
    goal = home + [-0.1, 0.05, 0.02]
    k_switch = 150  # mid-move: the tool is at ~0.3 m/s and accelerating
    descs: list[str] = []
    segs: list[Segment] = []

    def now(k: int) -> None:
        descs.append(seq.submit_goal(goal, k, preempt=True))
        segs.extend(seq.queue)

    x = stream(seq, range(0, 1200), {k_switch - 1: now})
    assert "2 motion(s) replaced" in descs[0], descs
    assert np.linalg.norm(x[k_switch, 3:6]) > 0.2  # it really was moving
    assert [s.name for s in segs] == ["target", "target (now)"]
    seg = segs[-1]
    assert seg.name == "target (now)" and seg.start_k == k_switch
    assert_continuous(x, k_switch, seq.online.initial_limits([home]).jerk_m_s3 * 1.0001)
    np.testing.assert_allclose(x[-1, :3], goal, atol=1e-9)
    np.testing.assert_allclose(x[-1, 3:], 0.0, atol=1e-9)


def test_unreachable_preempting_goal_is_refused_and_the_course_kept(thesis_robot: Robot) -> None:
    seq, home = make(thesis_robot)
    seq.submit_goal(home + [0.15, 0.0, 0.0], k_now=0)
    before = stream(seq, range(0, 700), {})
    seq2, _ = make(thesis_robot)
    seq2.submit_goal(home + [0.15, 0.0, 0.0], k_now=0)
    errors: list[str] = []

    def bad(k: int) -> None:
        for goal, dur in (([0.0, 0.0, -2.0], None), (home + [0.05, 0.0, 0.0], 61.0)):
            try:
                seq2.submit_goal(goal, k, duration_s=dur, preempt=True)
            except (UnreachableError, InputError) as exc:
                errors.append(str(exc))

    after = stream(seq2, range(0, 700), {100: bad})
    assert len(errors) == 2
    assert "unreachable" in errors[0] and "-2" in errors[0]
    assert "61" in errors[1] and "60" in errors[1]  # the value and the limit
    np.testing.assert_array_equal(before, after)  # the robot keeps its course


def test_halt_is_the_fastest_jerk_limited_stop_then_holds(thesis_robot: Robot) -> None:
    seq, home = make(thesis_robot)
    seq.submit_goal(home + [0.15, 0.0, 0.0], k_now=0)
    seq.submit_motion("home", k_now=0)
    k_stop = 250
    descs: list[str] = []
    segs: list[Segment] = []
    boxes = []

    def halt(k: int) -> None:
        boxes.append(seq.online.plan(seq.state_at(k + 1), stop=True).limits)
        descs.append(seq.halt(k))
        segs.extend(seq.queue)

    x = stream(seq, range(0, 600), {k_stop - 1: halt})
    assert descs[0].startswith("stop: from"), descs
    assert [s.name for s in segs] == ["target", "stop"]  # the cut move, then the stop; 'home' dropped
    seg, box = segs[-1], boxes[0]
    assert_continuous(x, k_stop, box.jerk_m_s3 * (1 + 1e-9))
    v0 = np.abs(x[k_stop, 3:6]).max()
    a0 = np.abs(x[k_stop, 6:]).max()
    # bound on one axis braking from v0, a0 with a box of (A, J): ramp the acceleration to -A,
    # hold it, ramp back: at most (a0 + A) / J + v0 / A + A / J
    A, J = box.acceleration_m_s2, box.jerk_m_s3
    stop_s = (len(seg.samples) - 1) * DT
    assert stop_s <= (a0 + A) / J + v0 / A + A / J + DT
    assert v0 > 0.3  # a real stop from speed
    rest = x[seg.end_k + 1:]
    np.testing.assert_allclose(rest[:, 3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(rest[:, :3], np.broadcast_to(rest[0, :3], rest[:, :3].shape), rtol=0, atol=1e-15)
