"""DeltaPlant: energy, loop closure, motors, friction, encoders, hard stops, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from delta_description import Robot
from delta_description.errors import InputError, ParameterError, SingularityError, UnreachableError
from delta_sim import DCMotor, DeltaDynamics, DeltaPlant, JointBackend, JointSample

DT = 1e-3


def free_energy_error(plant: DeltaPlant, theta: np.ndarray, theta_dot: np.ndarray,
                      duration_s: float = 0.5) -> tuple[float, float]:
    """Largest |E(t) - E(0)| over a zero-torque run, relative to |E(0)| and to max kinetic."""
    plant.reset(theta, theta_dot)
    e0 = sum(plant.energy())
    worst, max_kinetic = 0.0, 0.0
    for _ in range(round(duration_s / DT)):
        plant.step(np.zeros(3), DT)
        kinetic, potential = plant.energy()
        worst = max(worst, abs(kinetic + potential - e0))
        max_kinetic = max(max_kinetic, kinetic)
    return worst / abs(e0), worst / max_kinetic


def test_energy_is_conserved_in_free_motion_under_gravity(thesis_robot: Robot,
                                                         rng: np.random.Generator) -> None:
    # thrown upward, so the 0.5 s flight stays in the regular workspace (hard stops are off)
    plant = DeltaPlant(thesis_robot, friction=False, hard_stops=False, encoder_quantization=False)
    for _ in range(3):
        rel_e0, rel_kinetic = free_energy_error(plant, rng.uniform(0.0, 0.5, 3),
                                                rng.uniform(-9.0, -7.0, 3))
        assert rel_e0 < 1e-3 and rel_kinetic < 1e-6


def test_energy_is_conserved_in_free_motion_without_gravity(robot: Robot,
                                                           rng: np.random.Generator) -> None:
    weightless = dataclasses.replace(robot, gravity_m_s2=0.0)
    plant = DeltaPlant(weightless, friction=False, hard_stops=False, encoder_quantization=False)
    for _ in range(3):
        rel_e0, _ = free_energy_error(plant, rng.uniform(-0.3, 1.0, 3), rng.uniform(-2.0, 2.0, 3))
        assert rel_e0 < 1e-9


def test_friction_only_removes_energy(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot, friction=True, hard_stops=False, encoder_quantization=False)
    plant.reset([0.2, 0.3, 0.1], [-8.0, -7.5, -8.5])
    energies = [sum(plant.energy())]
    for _ in range(400):
        plant.step(np.zeros(3), DT)
        energies.append(sum(plant.energy()))
    steps = np.diff(energies)
    assert np.all(steps < 1e-9)
    assert energies[0] - energies[-1] > 0.01  # J: it really dissipated


def test_loop_closure_holds_over_60_s_at_1_khz(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot, encoder_quantization=True)
    sample = plant.reset([0.4, 0.4, 0.4])
    worst = 0.0
    phases = np.array([0.0, 2.1, 4.2])
    for k in range(60_000):
        t = k * DT
        target = 0.5 + 0.35 * np.sin(2 * np.pi * 0.4 * t + phases)
        tau = 60.0 * (target - sample.position_rad) - 4.0 * sample.velocity_rad_s - 3.0
        sample = plant.step(tau, DT)
        if k % 500 == 0:
            worst = max(worst, plant.loop_closure_error())
    worst = max(worst, plant.loop_closure_error())
    assert worst < 1e-9
    assert plant.true_state.time_s == pytest.approx(60.0)
    assert np.ptp(plant.true_state.theta) < 2.0  # still a sane pose after a minute


def test_motor_parameters_from_table_5_4(thesis_robot: Robot) -> None:
    m = DCMotor.from_actuator(thesis_robot.actuator)
    a = thesis_robot.actuator
    w0, wr = 1200 * 2 * np.pi / 60, 100 * 2 * np.pi / 60
    assert m.torque_constant_nm_per_a == pytest.approx(24.0 / w0, rel=1e-12)
    # rated point: P = K i w_r with i = (V - K w_r) / R
    i_rated = (24.0 - m.torque_constant_nm_per_a * wr) / m.resistance_ohm
    assert m.torque_constant_nm_per_a * i_rated * wr == pytest.approx(a.rated_power_w, rel=1e-12)
    assert m.resistance_ohm == pytest.approx(0.586667, rel=1e-5)
    assert m.rotor_damping_nm_s_per_rad == pytest.approx(5.2761e-3, rel=1e-4)


def test_no_load_voltage_step_reproduces_section_5_8(thesis_robot: Robot) -> None:
    """Figs. 5.13/5.14: gear shaft speed = rotor speed / r, gear torque = r x rotor torque."""
    m = DCMotor.from_actuator(thesis_robot.actuator)
    r = m.gear_ratio
    res = m.simulate_step(24.0, duration_s=0.6, dt_s=DT)
    np.testing.assert_allclose(res["gear_speed_rad_s"] * r, res["rotor_speed_rad_s"], rtol=1e-14)
    np.testing.assert_allclose(res["gear_torque_nm"], r * res["rotor_torque_nm"], rtol=1e-14)
    # steady state: K V / (K^2 + R B), a little under the 1200 rpm no-load speed
    w_ss = m.steady_speed_rad_s(24.0)
    assert res["rotor_speed_rad_s"][-1] == pytest.approx(w_ss, rel=1e-6)
    assert 1050 < w_ss * 60 / (2 * np.pi) < 1200
    assert res["current_a"][-1] == pytest.approx(
        m.rotor_damping_nm_s_per_rad * w_ss / m.torque_constant_nm_per_a, rel=1e-6)
    # the transient equals the exact solution of the linear 2-state model (to the RK4
    # integration error at the plant's internal step, ~1e-5)
    j = m.reflected_inertia_kg_m2
    n, k, rr, lh, b = r, m.torque_constant_nm_per_a, m.resistance_ohm, m.inductance_h, \
        m.rotor_damping_nm_s_per_rad
    a_mat = np.array([[-rr / lh, -k * n / lh], [n * k / j, -n * n * b / j]])
    x_ss = -np.linalg.solve(a_mat, np.array([24.0 / lh, 0.0]))
    for idx in (5, 20, 100):
        x = x_ss - scipy.linalg.expm(a_mat * res["time_s"][idx]) @ x_ss
        assert res["current_a"][idx] == pytest.approx(x[0], rel=1e-4, abs=1e-6)
        assert res["gear_speed_rad_s"][idx] == pytest.approx(x[1], rel=1e-4, abs=1e-8)
    # no-load current measurement of table 5.4: 0.2 A at 1.5 V
    low = m.simulate_step(1.5, duration_s=0.6, dt_s=DT)
    assert low["current_a"][-1] == pytest.approx(0.2, rel=1e-6)


def test_motor_mode_holds_against_gravity(robot: Robot) -> None:
    plant = DeltaPlant(robot, mode="motor", encoder_quantization=False)
    theta = np.array([0.3, 0.5, 0.4])
    g = DeltaDynamics(robot).gravity_torque(theta)
    m = plant.motor
    current = g / m.joint_torque_per_amp
    sample = plant.reset(theta, current_a=current)
    for _ in range(300):
        sample = plant.step(m.resistance_ohm * current, DT)
    assert sample.current_a is not None and sample.voltage_v is not None
    np.testing.assert_allclose(sample.current_a, current, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(plant.true_state.theta, theta, atol=1e-9)
    np.testing.assert_allclose(sample.effort_nm, g, rtol=1e-6)


def test_motor_mode_voltage_saturates_and_moves(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot, mode="motor")
    assert plant.max_internal_step_s < DT  # the electrics need sub-steps
    plant.reset([0.3, 0.3, 0.3])
    sample = plant.step([100.0, 0.0, 0.0], DT)
    assert sample.saturated and sample.voltage_v is not None and sample.voltage_v[0] == 24.0
    for _ in range(50):
        sample = plant.step([6.0, 0.0, 0.0], DT)
    assert plant.true_state.theta_dot[0] > 0.1  # positive voltage drives theta up


def test_step_charge_closes_the_armature_equation_over_each_step(thesis_robot: Robot) -> None:
    # L (i1 - i0) = u h - R q - N K (theta1 - theta0) holds for RK4's own quadrature q of the
    # current (the weights of its angle and current updates) to rounding, over steps of 0.1-8 ms
    # (1-8 internal sub-steps) and seeded random voltages: what a firmware's period-mean current
    # must be for the back-EMF speed to match the encoder. The endpoint average (i0 + i1) h / 2,
    # which the emulated firmware used, misses it when the current settles within the step
    # (L / R = 1.6 ms here): measured 0.028 V s, 3.5 V over 8 ms, ~0.6 rad/s of back-EMF speed.
    plant = DeltaPlant(thesis_robot, mode="motor")
    m = plant.motor
    rng = np.random.default_rng(7)
    plant.reset([0.3, 0.4, 0.5])
    assert plant.step_charge == (0.0, 0.0, 0.0)
    worst_rk4, worst_ends = 0.0, 0.0
    for _ in range(200):
        h = float(rng.uniform(1e-4, 8e-3))
        u = rng.uniform(-6.0, 6.0, 3)
        th0, _, i0 = (np.array(x) for x in plant.true_joints)
        plant.step(u, h)
        th1, _, i1 = (np.array(x) for x in plant.true_joints)
        lhs = m.inductance_h * (i1 - i0)
        rest = u * h - m.gear_ratio * m.torque_constant_nm_per_a * (th1 - th0)
        worst_rk4 = max(worst_rk4, float(np.abs(lhs - rest + m.resistance_ohm * np.array(plant.step_charge)).max()))
        worst_ends = max(worst_ends, float(np.abs(lhs - rest + m.resistance_ohm * 0.5 * (i0 + i1) * h).max()))
    assert worst_rk4 < 1e-12  # V s: rounding of ~1e-2 V s terms
    assert worst_ends > 1e-3  # the endpoint average is not it (measured 2.8e-2)


def test_torque_saturation(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot)
    plant.reset([0.3, 0.3, 0.3])
    sample = plant.step([100.0, -100.0, 1.0], DT)
    assert sample.saturated
    np.testing.assert_array_equal(sample.effort_nm, [5.0, -5.0, 1.0])
    assert not plant.step([1.0, 1.0, 1.0], DT).saturated


def test_hard_stop_holds_a_runaway(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot, friction=False)
    plant.reset([0.5, 0.5, 0.5])
    hit = False
    for _ in range(1500):
        sample = plant.step([5.0, 5.0, 5.0], DT)  # full torque downward
        hit = hit or sample.hit_limit
    hi = thesis_robot.limits.joint_max_rad
    assert hit and plant.hard_stop_hits > 0
    assert np.all(plant.true_state.theta < hi + 0.005)
    assert np.all(plant.true_state.theta > hi - 0.002)


def test_encoder_quantization_and_noise(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot)
    res = plant.encoder_resolution_rad
    assert res == pytest.approx(2 * np.pi / (2048 * 31))
    sample = plant.reset([0.31234, 0.2, 0.1])
    counts = sample.position_rad / res
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(sample.position_rad - plant.true_state.theta) <= res / 2 + 1e-15)
    noisy = [DeltaPlant(thesis_robot, noise_std_rad=1e-3, seed=s) for s in (1, 1, 2)]
    reads = [p.step([0.0, 0.0, 0.0], DT).position_rad for p in noisy]
    np.testing.assert_array_equal(reads[0], reads[1])
    assert not np.array_equal(reads[0], reads[2])
    assert np.max(np.abs(reads[0] - noisy[0].true_state.theta)) < 5e-3


def test_deterministic(thesis_robot: Robot) -> None:
    def run() -> list[JointSample]:
        plant = DeltaPlant(thesis_robot, noise_std_rad=1e-4, seed=7)
        plant.reset([0.2, 0.4, 0.6])
        return [plant.step([np.sin(k / 10), 1.0, -1.0], DT) for k in range(100)]

    a, b = run(), run()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.position_rad, y.position_rad)
        np.testing.assert_array_equal(x.velocity_rad_s, y.velocity_rad_s)


def test_bad_input_leaves_the_state_alone(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot)
    plant.reset([0.2, 0.3, 0.4])
    plant.step([0.1, 0.1, 0.1], DT)
    before = plant.true_state
    for cmd, dt, match in (([np.nan, 0.0, 0.0], DT, "finite"), ([np.inf, 0.0, 0.0], DT, "finite"),
                           ([0.0, 0.0], DT, "shape"), ([[0.0, 0.0, 0.0]], DT, "shape"),
                           ("abc", DT, "command"), ([0.0, 0.0, 0.0], 0.0, "dt"),
                           ([0.0, 0.0, 0.0], -1e-3, "dt"), ([0.0, 0.0, 0.0], float("nan"), "dt")):
        with pytest.raises(InputError, match=match):
            plant.step(cmd, dt)
    after = plant.true_state
    assert after.time_s == before.time_s
    np.testing.assert_array_equal(after.theta, before.theta)
    np.testing.assert_array_equal(after.theta_dot, before.theta_dot)
    with pytest.raises(UnreachableError):
        plant.reset([3.0, 0.0, 0.0])
    with pytest.raises(ParameterError, match="mode"):
        DeltaPlant(thesis_robot, mode="pwm")


def test_leaving_the_reachable_set_raises_with_the_state(thesis_robot: Robot) -> None:
    plant = DeltaPlant(thesis_robot, friction=False, hard_stops=False, encoder_quantization=False)
    plant.reset([0.8, 0.8, 0.8], [6.0, 6.0, 6.0])
    with pytest.raises((SingularityError, UnreachableError), match="last good state theta") as info:
        for _ in range(2000):
            plant.step(np.zeros(3), DT)
    state = plant.true_state
    assert repr(float(state.theta[0])) in str(info.value)
    assert np.all(np.isfinite(state.theta))
    plant.loop_closure_error()  # the kept state is still a valid, closed configuration


def test_backend_interface(thesis_robot: Robot) -> None:
    plant: JointBackend = DeltaPlant(thesis_robot, mode="torque")
    assert plant.mode == "torque"
    assert plant.joint_names == ("shoulder_1", "shoulder_2", "shoulder_3")
    sample = plant.reset([0.1, 0.2, 0.3])
    assert sample.current_a is None and sample.time_s == 0.0
    with pytest.raises(ValueError):
        sample.position_rad[0] = 1.0  # read-only
    step = plant.step([0.0, 0.0, 0.0], 0.002)
    assert step.time_s == pytest.approx(0.002)
    assert plant.read() is step
