"""Time-optimal re-timing (TOPP-RA), checked independently of how it was computed.

The re-timed trajectory is sampled on a grid ten times finer than the control grid (0.1 ms);
the samples' velocity must be the derivative of their positions (central differences), and the
samples go through the rigid inverse dynamics of ``delta_sim`` (not the coefficients the planner
handed to TOPP-RA): every joint torque plus the worst friction must stay within the margin x the
limit, every speed and acceleration within its limit. Time-optimality shows as "some constraint
is active all along": on every arc of the profile one limit is within 15 % of its bound, except
at the switching instants between arcs (at most 3 ms, a few grid intervals), and within 5 % for
at least 92 % of the motion; the rest is TOPP-RA's chattering along the velocity limit curve in
the corners (each grid interval touches the bound at one of its ends, the middle dips by up to
~13 %: measured on the pick-and-place leg).
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from delta_control.sequencer import MotionSequencer, MotionSettings, PlannedMotion
from delta_control.trajectory import (
    CircleTrajectory,
    CubicSplineJointTrajectory,
    LinearMove,
    PickPlaceCycle,
    Trajectory,
    plan,
    sample_trajectory,
)
from delta_control.trajectory.feasibility import inverse_dynamics_batch
from delta_control.trajectory.time_optimal import (
    TimeOptimalSettings,
    TimeOptimalTrajectory,
    motion_intervals,
    time_optimal,
)
from delta_description import Robot, load_robot
from delta_description.errors import InputError, LimitError, ParameterError, UnreachableError
from delta_kinematics import DeltaKinematics
from delta_sim.dynamics import DeltaDynamics

#: Fine check grid, s (the control grid is 1 ms, the planner's own check 0.25 ms).
FINE_DT = 1e-4
#: A constraint counts as active within 15 % of its bound (and "tight" within 5 %).
ACTIVE = 0.85
TIGHT = 0.95


def _pick(kin: DeltaKinematics) -> np.ndarray:
    return np.asarray(kin.forward(np.full(3, math.radians(20.0)))) + np.array([-0.1525, 0.0, 0.0])


def _verify(traj: TimeOptimalTrajectory, robot: Robot, kin: DeltaKinematics, dyn: DeltaDynamics,
            margin: float, optimal: bool = False) -> dict[str, float]:
    """Independent check of a re-timed trajectory; returns the peaks relative to their bounds.
    ``optimal``: also check that a constraint is active along it (the raw TOPP-RA profile; the
    smoothed one ramps between arcs over 10 ms)."""
    lim, fr = robot.limits, robot.friction
    t = np.arange(0.0, traj.duration, FINE_DT)
    s = sample_trajectory(traj, kin, t)
    # velocity = derivative of position; the acceleration jumps (bang-bang) cost a*h/2 per jump
    dp = np.gradient(s.cartesian_position, t, axis=0)
    peak_v = float(np.max(np.linalg.norm(s.cartesian_velocity, axis=1)))
    assert np.max(np.abs(dp - s.cartesian_velocity)[1:-1]) < 2e-3 * max(peak_v, 1e-3) + 30.0 * FINE_DT
    tau = inverse_dynamics_batch(dyn, s.joint_position, s.joint_velocity, s.joint_acceleration)
    friction = fr.viscous_nm_s_per_rad * lim.joint_speed_max_rad_s + fr.coulomb_nm
    u_tau = (np.max(np.abs(tau), axis=1) + friction) / (margin * lim.torque_limit_nm)
    u_w = np.max(np.abs(s.joint_velocity), axis=1) / lim.joint_speed_max_rad_s
    u_a = np.max(np.abs(s.joint_acceleration), axis=1) / lim.joint_acceleration_max_rad_s2
    u_v = np.linalg.norm(s.cartesian_velocity, axis=1) / lim.cartesian_speed_max_m_s
    # between the planner's 0.25 ms check points the torque may rise by a second-order sliver
    for name, u in (("torque", u_tau), ("speed", u_w), ("acceleration", u_a), ("tool speed", u_v)):
        assert float(np.max(u)) <= 1.0 + 1e-3, f"{name} at {100 * float(np.max(u)):.3f} % of its bound"
    peaks = {"torque": float(np.max(u_tau)), "speed": float(np.max(u_w)), "acceleration": float(np.max(u_a)),
             "tool_speed": float(np.max(u_v))}
    if not optimal:
        return peaks
    utilization = np.max(np.stack([u_tau, u_w, u_a, u_v]), axis=0)
    moving = np.zeros(t.size, dtype=bool)
    for a, b in traj.moves:
        moving |= (t > a) & (t < b)
    idle = moving & (utilization < ACTIVE)
    runs, run = [], 0
    for flag in idle:
        run = run + 1 if flag else 0
        runs.append(run)
    longest_s = max(runs, default=0) * FINE_DT
    assert longest_s <= 3e-3, f"no constraint active for {longest_s * 1e3:.1f} ms: not time-optimal"
    assert float(np.mean(utilization[moving] < TIGHT)) <= 0.08
    return peaks


@pytest.mark.parametrize("name", ["thesis_delta", "compact_delta"])
def test_fastest_pick_place_keeps_every_limit_and_is_bang_bang(name: str) -> None:
    robot = load_robot(name)
    kin, dyn = DeltaKinematics.from_robot(robot), DeltaDynamics(robot)
    cycle = PickPlaceCycle(_pick(kin), cycles=1, dwell_s=0.1)
    raw = time_optimal(cycle, robot, kin, dyn, TimeOptimalSettings(smoothing_s=0.0))
    peaks = _verify(raw, robot, kin, dyn, 0.85, optimal=True)
    assert max(peaks.values()) >= 0.99  # the binding limit is reached, not approached from afar
    fast = time_optimal(cycle, robot, kin, dyn)  # smoothed over 10 ms: 10 ms longer per leg, and more
    peaks = _verify(fast, robot, kin, dyn, 0.85)
    assert max(peaks.values()) >= 0.99
    assert raw.motion_s + 0.02 <= fast.motion_s <= raw.motion_s + 0.06
    # the same path: up 25 mm, across 305 mm, down, and back; the 0.1 s dwell kept
    assert len(fast.moves) == 2 and len(fast.rests) == 1
    start, end, where = fast.rests[0]
    assert end - start == pytest.approx(0.1, abs=1e-9)
    np.testing.assert_allclose(where, cycle.place, atol=1e-9)
    s = sample_trajectory(fast, kin, np.linspace(0.0, fast.duration, 3001))
    lift = s.cartesian_position[:, 2] - cycle.pick[2]
    assert float(np.max(lift)) == pytest.approx(0.025, abs=1e-6)
    assert float(np.max(s.cartesian_position[:, 0] - cycle.pick[0])) == pytest.approx(0.305, abs=1e-6)
    # much faster than the fixed timing (0.9 s per leg), and the result passes the feasibility check
    assert fast.motion_s < 0.7 * (cycle.duration - 0.1)
    plan(fast, robot, kin, 1e-3, dyn)


def test_fastest_other_paths_thesis_robot(thesis_robot: Robot) -> None:
    kin, dyn = DeltaKinematics.from_robot(thesis_robot), DeltaDynamics(thesis_robot)
    p0 = _pick(kin)
    paths: list[Trajectory] = [
        LinearMove(p0, p0 + np.array([0.1, 0.1, -0.05]), 1.0),
        CircleTrajectory(p0 + np.array([0.1525, 0.0, 0.0]), cycles=0.5, ramp_s=0.5),
        CubicSplineJointTrajectory(np.array([[0.3, 0.3, 0.3], [0.6, 0.2, 0.4], [0.4, 0.5, 0.1], [0.3, 0.3, 0.3]]),
                                   [0.0, 1.0, 2.0, 3.0], "continuous"),
    ]
    for traj in paths:
        fast = time_optimal(traj, thesis_robot, kin, dyn, TimeOptimalSettings(torque_margin=0.8))
        assert fast.space == traj.space
        _verify(fast, thesis_robot, kin, dyn, 0.8)
        assert fast.duration < traj.duration
        # same end points, at rest, and held before and after
        a = traj.evaluate(np.array([0.0, traj.duration]))[0]
        b = fast.evaluate(np.array([-1.0, 0.0, fast.duration, fast.duration + 1.0]))
        np.testing.assert_allclose(b[0], a[[0, 0, 1, 1]], atol=1e-9)
        assert not np.any(b[1][[0, 3]]) and not np.any(b[2][[0, 3]])


def test_straight_line_speed_limited_time_is_the_trapezoid_bound(thesis_robot: Robot) -> None:
    """A long vertical line far from the torque limit: the minimum time under the tool-speed limit
    alone is L / v + (the time to reach v): TOPP-RA cannot be faster than L / v_max."""
    kin = DeltaKinematics.from_robot(thesis_robot)
    a, b = np.array([0.0, 0.0, -0.55]), np.array([0.0, 0.0, -0.95])
    fast = time_optimal(LinearMove(a, b, 2.0), thesis_robot, kin)
    v = thesis_robot.limits.cartesian_speed_max_m_s
    assert fast.duration > 0.4 / v
    assert fast.duration < 0.4 / v + 0.15  # accelerating to 1 m/s takes well under 0.1 s each way here


def test_margin_trades_time(thesis_robot: Robot) -> None:
    kin, dyn = DeltaKinematics.from_robot(thesis_robot), DeltaDynamics(thesis_robot)
    p0 = _pick(kin)
    line = LinearMove(p0, p0 + np.array([0.305, 0.0, 0.0]), 1.0)  # the across move, torque-bound
    slow = time_optimal(line, thesis_robot, kin, dyn, TimeOptimalSettings(torque_margin=0.7))
    fast = time_optimal(line, thesis_robot, kin, dyn, TimeOptimalSettings(torque_margin=0.95))
    assert fast.motion_s < slow.motion_s


def test_rests_found_exactly() -> None:
    cycle = PickPlaceCycle((0.0, 0.0, -0.7), cycles=2, dwell_s=0.25)
    got = motion_intervals(cycle)
    leg = cycle.leg_s
    want = [(0.0, leg), (leg + 0.25, 2 * leg + 0.25), (2 * leg + 0.5, 3 * leg + 0.5), (3 * leg + 0.75, 4 * leg + 0.75)]
    np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-9)
    # without a dwell the reversal at the place point is still a stop (a cusp of the path)
    no_dwell = PickPlaceCycle((0.0, 0.0, -0.7), cycles=1, dwell_s=0.0)
    got = motion_intervals(no_dwell)
    assert len(got) == 2 and got[0][1] == pytest.approx(no_dwell.leg_s, abs=2e-3)


def test_infeasible_paths_refused_with_limit_and_amount(thesis_robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(thesis_robot)
    # both ends inside the joint limits, the straight line between them is not (arm 2 raised 60 deg)
    a, b = np.array([-0.48, 0.03, -0.33]), np.array([0.17, 0.43, -0.48])
    assert kin.within_joint_limits(kin.inverse(a)) and kin.within_joint_limits(kin.inverse(b))
    with pytest.raises(LimitError, match=r"joint limit exceeded: shoulder_2 = .* by 0\.3"):
        time_optimal(LinearMove(a, b, 1.0), thesis_robot, kin)
    # a payload whose weight alone needs more than the planning torque: no timing helps
    heavy = thesis_robot.with_payload(6.0)
    p0 = _pick(kin)
    with pytest.raises(LimitError, match=r"holding the path still .* by"):
        time_optimal(LinearMove(p0, p0 + np.array([0.05, 0.0, 0.0]), 1.0), heavy, kin)
    # set points have no path
    from delta_control.trajectory import StepJointReference

    with pytest.raises(InputError, match="set-point"):
        time_optimal(StepJointReference(np.zeros(3), np.full(3, 0.3), 0.0, 1.0), thesis_robot, kin)
    with pytest.raises(InputError, match="too long to re-time at once"):  # 14 turns, 9.1 m > 8 m
        time_optimal(CircleTrajectory(p0 + np.array([0.1525, 0.0, 0.0]), cycles=14.0), thesis_robot, kin)
    with pytest.raises(ParameterError, match="torque_margin"):
        TimeOptimalSettings(torque_margin=1.5)
    with pytest.raises(ParameterError, match="torque_margin"):
        TimeOptimalSettings(torque_margin=float("nan"))


def _sequencer(robot: Robot) -> tuple[MotionSequencer, DeltaKinematics]:
    kin = DeltaKinematics.from_robot(robot)
    home = tuple(float(v) for v in kin.forward(np.full(3, 0.5)))
    settings = MotionSettings(home_position=home, circle_center=(0.0, 0.0, -0.7), pick_position=(-0.1525, 0.0, -0.75))
    return MotionSequencer(robot, kin, 1e-3, settings, home, DeltaDynamics(robot)), kin


def test_sequencer_fastest_goal_and_pick_place(thesis_robot: Robot) -> None:
    seq, _ = _sequencer(thesis_robot)
    text = seq.submit_goal([0.05, 0.05, -0.7], 0, duration_s="fastest")
    assert "target [0.05, 0.05, -0.7] m in" in text
    timed = seq.queue[-1]
    seq2, _ = _sequencer(thesis_robot)
    seq2.submit_goal([0.05, 0.05, -0.7], 0)  # automatic timing: half the tool speed limit
    assert len(timed.samples) < len(seq2.queue[-1].samples)
    # as the trajectory node does it: planned on another thread from where the queue ends, then queued
    planned: list[PlannedMotion] = []
    thread = threading.Thread(target=lambda: planned.append(seq.prepare_motion("pick-place", fastest=True,
                                                                                 start=seq.tail_position)))
    thread.start()
    thread.join()
    assert [s.name for s in seq.queue] == ["target"]  # planning does not touch the queue
    seq.commit(planned[0], 0)
    assert [s.name for s in seq.queue] == ["target", "pick-place approach", "pick-place"]
    assert len(seq.queue[-1].samples) * 1e-3 < 1.3  # 2 legs + dwell; 1.9 s at the fixed timing
    assert seq.queue[1].start_k == seq.queue[0].end_k + 1 and seq.queue[2].start_k == seq.queue[1].end_k + 1
    # a refusal is raised by the planning, the queue unchanged
    with pytest.raises(LimitError, match="joint limit exceeded: shoulder_1"):
        seq.prepare_goal([0.3, 0.0, -0.45], duration_s="fastest")  # shoulder_1 beyond joint_min_rad
    assert [s.name for s in seq.queue] == ["target", "pick-place approach", "pick-place"]
    # a plan whose start is no longer where the motions end (a stop came meanwhile) is refused
    stale = seq.prepare_goal([0.0, 0.0, -0.7])
    seq.halt(0)
    with pytest.raises(InputError, match="was planned from"):
        seq.commit(stale, 0)


def test_sequencer_refuses_bad_fastest_requests_and_keeps_its_course(thesis_robot: Robot) -> None:
    seq, _ = _sequencer(thesis_robot)
    seq.submit_goal([-0.48, 0.03, -0.33], 0)
    before = [(s.name, s.start_k, len(s.samples)) for s in seq.queue]
    with pytest.raises(LimitError, match="joint limit exceeded"):
        seq.submit_goal([0.17, 0.43, -0.48], 0, duration_s="fastest")  # the line passes a joint limit
    with pytest.raises(UnreachableError):
        seq.submit_goal([0.0, 0.0, -2.0], 0, duration_s="fastest")
    with pytest.raises(InputError, match="'fastest'"):
        seq.submit_goal([0.0, 0.0, -0.7], 0, duration_s="quick")
    with pytest.raises(InputError, match="preempting"):
        seq.submit_goal([0.0, 0.0, -0.7], 0, duration_s="fastest", preempt=True)
    assert [(s.name, s.start_k, len(s.samples)) for s in seq.queue] == before
    with pytest.raises(ParameterError, match="fastest_torque_margin"):
        MotionSettings(home_position=(0, 0, -0.7), circle_center=(0, 0, -0.7), pick_position=(0, 0, -0.7),
                       fastest_torque_margin=0.0)
