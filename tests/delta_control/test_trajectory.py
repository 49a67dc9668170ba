"""Trajectory generators: boundary conditions, derivative consistency, feasibility refusals."""

from __future__ import annotations

import numpy as np
import pytest

from delta_control.trajectory import (
    CircleTrajectory,
    CubicJointTrajectory,
    CubicSplineJointTrajectory,
    CubicTimeScaling,
    FeasibilityReport,
    LinearMove,
    PickPlaceCycle,
    QuinticJointTrajectory,
    QuinticTimeScaling,
    TrapezoidalJointTrajectory,
    TrapezoidalTimeScaling,
    check_trajectory,
    cubic_coefficients,
    plan,
    sample_trajectory,
)
from delta_description import Robot
from delta_description.errors import InputError, LimitError, UnreachableError
from delta_kinematics import DeltaKinematics


def _numeric_derivative_check(traj, t, rtol=1e-5, atol=1e-7):
    """Central differences of position/velocity must match velocity/acceleration."""
    h = 1e-6
    p_plus, v_plus, _ = traj.evaluate(t + h)
    p_minus, v_minus, _ = traj.evaluate(t - h)
    _, v, a = traj.evaluate(t)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, rtol=rtol, atol=atol)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, rtol=rtol, atol=max(atol, 1e-5))


def test_cubic_reaches_end_point_at_rest() -> None:
    q0, qf = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.4, -0.1])
    traj = CubicJointTrajectory(q0, qf, 0.8)
    p, v, _ = traj.evaluate([0.0, 0.8])
    np.testing.assert_allclose(p[0], q0, atol=1e-15)
    np.testing.assert_allclose(p[1], qf, atol=1e-14)
    np.testing.assert_allclose(v, 0.0, atol=1e-14)
    # The thesis's eq. 4.5 (a3 = +3 d / T^3) would end at q0 + 6 d: ours is -2 d / T^3.
    c = cubic_coefficients(0.0, 1.0, 2.0)
    np.testing.assert_allclose(c, [0.0, 0.0, 0.75, -0.25])
    # Mid-point of a rest-to-rest cubic is halfway, with peak speed 1.5 d / T.
    pm, vm, am = traj.evaluate(0.4)
    np.testing.assert_allclose(pm[0], 0.5 * (q0 + qf), atol=1e-14)
    np.testing.assert_allclose(vm[0], 1.5 * (qf - q0) / 0.8, rtol=1e-12)
    np.testing.assert_allclose(am[0], 0.0, atol=1e-12)


def test_cubic_with_end_velocities_matches_conditions() -> None:
    c = cubic_coefficients(0.2, 1.0, 0.5, 0.3, -0.7)
    T = 0.5
    pos = c[0] + c[1] * T + c[2] * T**2 + c[3] * T**3
    vel = c[1] + 2 * c[2] * T + 3 * c[3] * T**2
    assert pos == pytest.approx(1.0, abs=1e-14)
    assert vel == pytest.approx(-0.7, abs=1e-13)


@pytest.mark.parametrize("rule", ["heuristic", "continuous"])
def test_via_point_spline(rule: str) -> None:
    pts = np.array([[0.0, 0.0, 0.0], [0.3, -0.1, 0.2], [0.5, 0.2, 0.1], [0.1, 0.1, 0.4]])
    times = [0.0, 0.5, 1.2, 2.0]
    traj = CubicSplineJointTrajectory(pts, times, velocities=rule)
    p, v, _ = traj.evaluate(times)
    np.testing.assert_allclose(p, pts, atol=1e-13)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-13)
    # Heuristic: joint 1 rises then rises then falls -> via velocity at point 1 is the mean slope.
    if rule == "heuristic":
        s1, s2 = 0.3 / 0.5, 0.2 / 0.7
        assert v[1, 0] == pytest.approx(0.5 * (s1 + s2))
        assert v[2, 0] == 0.0  # slope changes sign
    # Position and velocity continuous at the vias; acceleration too for "continuous".
    for tv in times[1:-1]:
        pl, vl, al = traj.evaluate(tv - 1e-9)
        pr, vr, ar = traj.evaluate(tv + 1e-9)
        np.testing.assert_allclose(pl, pr, atol=1e-8)
        np.testing.assert_allclose(vl, vr, atol=1e-7)
        if rule == "continuous":
            np.testing.assert_allclose(al, ar, atol=1e-6)
    _numeric_derivative_check(traj, np.array([0.2, 0.9, 1.7]))


def test_quintic_boundary_conditions() -> None:
    traj = QuinticJointTrajectory([0, 0, 0], [1, 2, 3], 1.5, start_velocity=[0.1, 0, 0],
                                  goal_acceleration=[0, 0.5, 0])
    p, v, a = traj.evaluate([0.0, 1.5])
    np.testing.assert_allclose(p[1], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(v[0], [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(a[1], [0, 0.5, 0], atol=1e-11)
    _numeric_derivative_check(traj, np.array([0.3, 0.75, 1.2]))


def test_time_scalings() -> None:
    for sc in (CubicTimeScaling(0.7), QuinticTimeScaling(0.7)):
        s, sd, _ = sc.evaluate([0.0, 0.7, 2.0])
        np.testing.assert_allclose(s, [0.0, 1.0, 1.0], atol=1e-14)
        np.testing.assert_allclose(sd, 0.0, atol=1e-14)
    q = QuinticTimeScaling(2.0)
    assert q.peak_rate == pytest.approx(1.875 / 2.0, rel=1e-4)
    trap = TrapezoidalTimeScaling(rate_max=2.0, acceleration_max=10.0)
    assert trap.duration == pytest.approx(0.5 + 0.2)  # 1 / v + v / a
    s, sd, sdd = trap.evaluate(np.linspace(0, trap.duration, 1001))
    assert s[-1] == pytest.approx(1.0)
    assert np.max(sd) == pytest.approx(2.0)
    assert np.max(np.abs(sdd)) == pytest.approx(10.0)
    tri = TrapezoidalTimeScaling(rate_max=10.0, acceleration_max=4.0)  # never reaches 10
    assert tri.cruise_rate == pytest.approx(2.0)
    assert tri.duration == pytest.approx(1.0)


def test_trapezoidal_joint_is_synchronized_and_limited() -> None:
    traj = TrapezoidalJointTrajectory([0, 0, 0], [1.0, -0.5, 0.2], velocity_max=2.0, acceleration_max=[8, 8, 1])
    t = np.linspace(0, traj.duration, 2001)
    p, v, a = traj.evaluate(t)
    np.testing.assert_allclose(p[-1], [1.0, -0.5, 0.2], atol=1e-12)
    assert np.max(np.abs(v), axis=0) == pytest.approx([2.0, 1.0, 0.4], rel=1e-3)
    assert np.all(np.max(np.abs(a), axis=0) <= np.array([8, 8, 1]) + 1e-9)
    assert np.max(np.abs(a[:, 2])) == pytest.approx(1.0)  # joint 3 binds: 1 / 0.2 < 8 / 1


def test_circle_starts_at_rest_and_runs_at_speed(thesis_robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(thesis_robot)
    z0 = float(kin.forward(np.full(3, 0.35))[2])
    circ = CircleTrajectory((0.0, 0.0, z0), radius_m=0.1, frequency_hz=0.5, cycles=1.0, ramp_s=0.8)
    p, v, a = circ.evaluate([0.0, circ.duration])
    np.testing.assert_allclose(p[0], [0.1, 0.0, z0], atol=1e-15)
    np.testing.assert_allclose(v, 0.0, atol=1e-14)
    np.testing.assert_allclose(a, 0.0, atol=1e-13)
    t0, t1 = circ.steady_window
    tt = np.linspace(t0, t1, 101)
    p, v, a = circ.evaluate(tt)
    np.testing.assert_allclose(np.linalg.norm(p[:, :2], axis=1), 0.1, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 2 * np.pi * 0.5 * 0.1, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), (np.pi) ** 2 * 0.1, rtol=1e-12)
    _numeric_derivative_check(circ, np.array([0.1, 0.5, 1.3, 2.5, 2.9]))
    # Joint space through the kinematics: J theta_dot reproduces v.
    s = sample_trajectory(circ, kin, np.linspace(0, circ.duration, 50))
    np.testing.assert_allclose(kin.cartesian_velocity(s.joint_position, s.joint_velocity), s.cartesian_velocity,
                               atol=1e-12)
    np.testing.assert_allclose(
        kin.cartesian_acceleration(s.joint_position, s.joint_velocity, s.joint_acceleration),
        s.cartesian_acceleration, atol=1e-10)


def test_pick_place_cycle_geometry() -> None:
    pick = np.array([-0.1525, 0.0, -0.65])
    cyc = PickPlaceCycle(pick, lift_s=0.2, move_s=0.7, blend_s=0.1, dwell_s=0.1)
    t = np.linspace(0.0, cyc.duration, 4001)
    p, v, _ = cyc.evaluate(t)
    np.testing.assert_allclose(p[0], pick, atol=1e-15)
    np.testing.assert_allclose(p[-1], pick, atol=1e-12)
    assert np.max(p[:, 2]) - pick[2] == pytest.approx(0.025, abs=1e-9)
    assert np.max(p[:, 0]) == pytest.approx(pick[0] + 0.305, abs=1e-9)
    # Rounded corners: the tool is already moving across before it reaches the top.
    k = int(np.argmin(np.abs(t - 0.15)))
    assert v[k, 0] > 0.0 and p[k, 2] < pick[2] + 0.025 - 1e-4
    _numeric_derivative_check(cyc, np.array([0.05, 0.15, 0.6, 0.97, 1.3]))


def test_feasibility_accepts_and_reports(robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(robot)
    home = kin.forward(np.full(3, 0.35))
    samples, rep = plan(LinearMove(home, home + [0.05, 0.03, -0.02], 0.6), robot, kin, 1e-3)
    assert len(samples) == 601
    assert 0.0 < rep.peak_cartesian_speed_m_s < robot.limits.cartesian_speed_max_m_s
    assert rep.min_singularity_margin > robot.limits.min_inverse_condition


def test_feasibility_refuses_with_the_limit_named(thesis_robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(thesis_robot)
    home = kin.forward(np.full(3, 0.35))
    with pytest.raises(UnreachableError, match=r"workspace limit.*t = "):
        plan(LinearMove(home, home + [0.0, 0.0, -2.0], 1.0), thesis_robot, kin, 1e-2)
    with pytest.raises(LimitError, match=r"Cartesian speed limit.*exceeded.*by .* m/s"):
        plan(LinearMove(home, home + [0.25, 0.0, 0.0], 0.4), thesis_robot, kin, 1e-3)
    with pytest.raises(LimitError, match=r"joint limit exceeded: shoulder_1 = 1.8 rad.*joint_max_rad = 1.6 rad by 0.2"):
        plan(CubicJointTrajectory([0.3, 0.3, 0.3], [1.8, 0.3, 0.3], 2.0), thesis_robot, kin, 1e-2)
    with pytest.raises(LimitError, match=r"joint acceleration limit.*shoulder_2"):
        plan(CubicJointTrajectory([0.3, 0.3, 0.3], [0.3, 0.6, 0.3], 0.15), thesis_robot, kin, 1e-3)


def test_bad_inputs_rejected() -> None:
    with pytest.raises(InputError, match="shape"):
        CubicJointTrajectory([0, 0], [1, 1, 1], 1.0)
    with pytest.raises(InputError, match="increasing"):
        CubicSplineJointTrajectory(np.zeros((3, 3)), [0.0, 1.0, 0.5])
    with pytest.raises(InputError, match="finite"):
        CubicJointTrajectory([0, 0, 0], [1, 1, 1], 1.0).evaluate(np.nan)
    with pytest.raises(ValueError, match="duration_s"):
        CubicJointTrajectory([0, 0, 0], [1, 1, 1], -1.0)


def test_check_trajectory_torque_limit_uses_dynamics(thesis_robot: Robot) -> None:
    """A fake-free torque check: a linear 'dynamics' tau = 10 * theta_ddot must trip the limit."""

    class Scaled:
        def inverse(self, theta, theta_dot, theta_ddot):
            return 10.0 * np.asarray(theta_ddot)

    kin = DeltaKinematics.from_robot(thesis_robot)
    traj = CubicJointTrajectory([0.3, 0.3, 0.3], [0.3, 0.3, 0.5], 0.5)  # peak accel 4.8 rad/s^2
    s = sample_trajectory(traj, kin, np.linspace(0, 0.5, 501))
    with pytest.raises(LimitError, match=r"torque limit.*shoulder_3.*48 N m.*by 43"):
        check_trajectory(s, thesis_robot, kin, Scaled())


# ----- the torque check on coarse samples (feasibility.peak_torque) --------------------------------------------
# The default check computes M and h every ~5 ms and the inverse dynamics only where the peak may be; it must
# give what the inverse dynamics of every sample (torque_stride=1) gives: the same verdict, the same worst sample
# and joint in the refusal, the same peak to 1e-12 relative (the peak is the same sample's inverse dynamics, so
# in fact bit for bit).

class _CountingDynamics:
    """The real DeltaDynamics, counting the rows its inverse dynamics and mass_and_bias are run on."""

    def __init__(self, robot: Robot) -> None:
        from delta_sim.dynamics import DeltaDynamics

        self.dynamics = DeltaDynamics(robot)
        self.inverse_rows = 0
        self.mass_and_bias_calls = 0

    def inverse(self, theta, theta_dot, theta_ddot):
        self.inverse_rows += int(np.asarray(theta).size // 3)
        return self.dynamics.inverse(theta, theta_dot, theta_ddot)

    def mass_and_bias(self, theta, theta_dot):
        self.mass_and_bias_calls += 1
        return self.dynamics.mass_and_bias(theta, theta_dot)


def _torque_check_cases(robot: Robot, kin: DeltaKinematics, dyn) -> list:
    """(name, trajectory, period) of every packaged kind, seeded, within the speed and acceleration limits."""
    from delta_control.trajectory.time_optimal import TimeOptimalSettings, time_optimal

    rng = np.random.default_rng(20261215)
    lim = robot.limits
    home = kin.forward(np.full(3, 0.5))
    reach = 0.06 if lim.torque_limit_nm > 4.0 else 0.03  # the compact robot's workspace is smaller
    cases: list = []
    for i in range(3):
        d = rng.uniform(-reach, reach, 3)
        cases.append((f"line-{i}", LinearMove(home, home + d, float(rng.uniform(0.3, 0.6))), 1e-3))
    cases.append(("circle", CircleTrajectory(home, radius_m=reach, frequency_hz=0.8, cycles=1.0, ramp_s=0.3),
                  1e-3))
    pick = PickPlaceCycle(home, height_m=0.02, distance_m=2.0 * reach, lift_s=0.15, move_s=0.4, blend_s=0.08,
                          dwell_s=0.05)
    cases.append(("pick-place", pick, 1e-3))
    cases.append(("pick-place fastest", time_optimal(pick, robot, kin, dyn), 1e-3))
    cases.append(("pick-place fastest unsmoothed (bang-bang)",
                  time_optimal(pick, robot, kin, dyn, TimeOptimalSettings(smoothing_s=0.0)), 1e-3))
    for i in range(3):
        q0 = np.full(3, 0.5) + rng.uniform(-0.1, 0.1, 3)
        q1 = q0 + rng.uniform(-0.3, 0.3, 3)
        v_max = float(rng.uniform(0.2, 0.5)) * lim.joint_speed_max_rad_s
        a_max = float(rng.uniform(0.5, 1.0)) * lim.joint_acceleration_max_rad_s2
        trap = TrapezoidalJointTrajectory(q0, q1, velocity_max=v_max, acceleration_max=a_max)
        cases.append((f"trapezoid-{i}", trap, float(rng.choice([1e-3, 1.0 / 1500.0, 5e-4]))))
    # accelerating for less than the 5 ms between the coarse samples: its torque pulse falls between them
    cases.append(("trapezoid, short acceleration", TrapezoidalJointTrajectory(
        np.full(3, 0.5), np.full(3, 0.5) + [0.15, -0.1, 0.05], velocity_max=0.003 * lim.joint_acceleration_max_rad_s2,
        acceleration_max=lim.joint_acceleration_max_rad_s2), 1e-3))
    pts = np.full((4, 3), 0.5) + rng.uniform(-0.1, 0.1, (4, 3))
    cases.append(("spline, acceleration jumps at the vias",
                  CubicSplineJointTrajectory(pts, [0.0, 0.3, 0.7, 1.0], velocities="heuristic"), 1e-3))
    cases.append(("quintic joint", QuinticJointTrajectory(pts[0], pts[1], 0.4), 2e-3))
    return cases


def _with_torque_limit(robot: Robot, limit: float) -> Robot:
    from dataclasses import replace

    return replace(robot, limits=replace(robot.limits, torque_limit_nm=limit))


def _verdict(samples, robot: Robot, kin: DeltaKinematics, dyn, **kw) -> object:
    """The report, or the refusal's message."""
    try:
        return check_trajectory(samples, robot, kin, dyn, **kw)
    except LimitError as exc:
        return str(exc)


def test_torque_check_on_coarse_samples_judges_as_every_sample(robot: Robot) -> None:
    from delta_control.trajectory.feasibility import peak_torque, torque_stride_for

    kin = DeltaKinematics.from_robot(robot)
    dyn = _CountingDynamics(robot)
    refused = rows = cost = 0
    cases = _torque_check_cases(robot, kin, dyn.dynamics)
    for name, traj, dt in cases:
        samples = sample_trajectory(traj, kin, np.arange(round(traj.duration / dt) + 1) * dt)
        stride = torque_stride_for(samples)
        assert abs(stride * dt - 0.005) <= 0.5 * dt + 1e-12, name  # ~5 ms apart
        k_full = peak_torque(dyn.dynamics, samples, 1)
        dyn.inverse_rows = dyn.mass_and_bias_calls = 0
        assert peak_torque(dyn, samples, stride) == k_full, name  # (peak, sample, joint), bit for bit
        # what it costs: M and h on every stride-th sample, the inverse dynamics on those that may hold the peak
        # (a few near a smooth peak; more where the torque is flat at its peak: a trapezoid's acceleration,
        # TOPP-RA's unsmoothed profile along its torque bound)
        assert dyn.mass_and_bias_calls <= len(samples) // stride + 4, name
        rows += len(samples)
        cost += dyn.mass_and_bias_calls + dyn.inverse_rows
        # the robot's own limit, the limit just above the peak (accepted), just below it by 1e-6 of it and
        # well below it (refused): the same report, or the same refusal (limit, joint, time, sample, excess)
        peak = k_full[0]
        for limit in (robot.limits.torque_limit_nm, peak * (1 + 1e-6), peak * (1 - 1e-6), 0.8 * peak):
            judged = _with_torque_limit(robot, limit)
            full = _verdict(samples, judged, kin, dyn.dynamics, torque_stride=1)
            assert _verdict(samples, judged, kin, dyn.dynamics) == full, (name, limit)
            if limit < peak:
                assert isinstance(full, str) and full.startswith("torque limit") and f"(sample {k_full[1]})" in full
                refused += 1
            else:
                assert isinstance(full, FeasibilityReport) and full.peak_torque_nm == peak, (name, limit)
    assert refused >= 2 * len(cases)
    assert cost < 0.3 * rows, (cost, rows)


def test_torque_stride_refuses_nonsense(thesis_robot: Robot) -> None:
    from delta_sim.dynamics import DeltaDynamics

    kin = DeltaKinematics.from_robot(thesis_robot)
    s = sample_trajectory(CubicJointTrajectory([0.3, 0.3, 0.3], [0.3, 0.3, 0.5], 0.5), kin, np.linspace(0, 0.5, 51))
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InputError, match=rf"torque_stride must be an integer >= 1.*got {bad!r}"):
            check_trajectory(s, thesis_robot, kin, DeltaDynamics(thesis_robot), torque_stride=bad)  # type: ignore[arg-type]
