"""DeltaDynamics (Pinocchio closed chain) against the independent closed-form thesis model."""

from __future__ import annotations

import numpy as np
import pytest

from delta_description import Robot
from delta_description.errors import InputError, ParameterError, UnreachableError
from delta_sim import ClosedFormDynamics, DeltaDynamics

N_STATES = 25


def random_states(robot: Robot, rng: np.random.Generator, n: int = N_STATES
                  ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Seeded states of the workspace: angles in the joint range that close the loops."""
    cf = ClosedFormDynamics(robot)
    lo, hi = robot.limits.joint_min_rad, robot.limits.joint_max_rad
    out = []
    while len(out) < n:
        th = rng.uniform(lo + 0.2, hi - 0.3, 3)
        try:
            cf.platform_position(th)
        except UnreachableError:
            continue
        out.append((th, rng.uniform(-3.0, 3.0, 3), rng.uniform(-5.0, 5.0, 3),
                    rng.uniform(-50.0, 50.0, 3)))
    return out


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


def test_lumped_pinocchio_matches_closed_form(robot: Robot, rng: np.random.Generator) -> None:
    dyn = DeltaDynamics(robot, forearm_model="lumped")
    cf = ClosedFormDynamics(robot)
    worst = {"forward": 0.0, "inverse": 0.0, "mass": 0.0, "gravity": 0.0}
    for th, thd, tau, thdd in random_states(robot, rng):
        worst["forward"] = max(worst["forward"], rel(dyn.forward(th, thd, tau),
                                                     cf.forward(th, thd, tau)))
        worst["inverse"] = max(worst["inverse"], rel(dyn.inverse(th, thd, thdd),
                                                     cf.inverse(th, thd, thdd)))
        worst["mass"] = max(worst["mass"], rel(dyn.mass_matrix(th), cf.mass_matrix(th)))
        worst["gravity"] = max(worst["gravity"], rel(dyn.gravity_torque(th), cf.gravity_torque(th)))
    assert max(worst.values()) < 1e-9, worst


def test_closed_form_coriolis_matches(robot: Robot, rng: np.random.Generator) -> None:
    dyn = DeltaDynamics(robot, forearm_model="lumped")
    cf = ClosedFormDynamics(robot)
    for th, thd, _, _ in random_states(robot, rng, 8):
        expected = cf.coriolis_matrix(th, thd) @ thd
        assert rel(dyn.coriolis(th, thd), expected) < 1e-9


def test_rigid_differs_from_lumped_by_a_few_percent(robot: Robot, rng: np.random.Generator) -> None:
    rigid, lumped = DeltaDynamics(robot, "rigid"), DeltaDynamics(robot, "lumped")
    diffs = [rel(rigid.forward(th, thd, tau), lumped.forward(th, thd, tau))
             for th, thd, tau, _ in random_states(robot, rng, 10)]
    # the models differ only in the forearm's transverse inertia (m_b l_b^2/6 vs m_b l_b^2/2)
    assert 1e-3 < max(diffs) < 0.25
    m_r, m_l = rigid.mass_matrix([0.3, 0.3, 0.3]), lumped.mass_matrix([0.3, 0.3, 0.3])
    assert np.all(np.linalg.eigvalsh(m_l - m_r) > 0.0)  # lumped puts the mass further out
    np.testing.assert_allclose(rigid.gravity_torque([0.3, 0.2, 0.5]),
                               lumped.gravity_torque([0.3, 0.2, 0.5]), rtol=1e-12)


def test_rigid_kinetic_energy_is_the_parallelogram_formula(thesis_robot: Robot) -> None:
    """T = sum over arms of the upper arm, m_b/4 |B'+C'|^2 + m_b/12 |C'-B'|^2, platform."""
    r = thesis_robot
    dyn = DeltaDynamics(r, "rigid")
    th, thd = np.array([0.4, 0.1, 0.7]), np.array([1.5, -2.0, 0.8])
    _, pd = dyn.platform_state(th, thd)
    la, mb = r.geometry.upper_arm_length, r.inertia.forearm_rod_mass
    expected = 0.5 * r.moving_platform_mass * pd @ pd
    for k in range(3):
        phi = 2 * np.pi * k / 3
        rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
        bd = rz @ np.array([-la * np.sin(th[k]), 0.0, -la * np.cos(th[k])]) * thd[k]
        expected += 0.5 * r.upper_arm_inertia_about_shoulder * thd[k] ** 2
        expected += mb / 4 * (bd + pd) @ (bd + pd) + mb / 12 * (pd - bd) @ (pd - bd)
    kinetic, _ = dyn.energy(th, thd)
    assert kinetic == pytest.approx(expected, rel=1e-12)


def test_gravity_sign_and_potential_gradient(robot: Robot) -> None:
    dyn = DeltaDynamics(robot)
    # arms horizontal: the motors must lift, so the holding torque is negative
    assert np.all(dyn.gravity_torque(np.zeros(3)) < 0.0)
    th, h = np.array([0.2, 0.5, 0.9]), 1e-6
    grad = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        grad[k] = (dyn.energy(th + e, np.zeros(3))[1] - dyn.energy(th - e, np.zeros(3))[1]) / (2 * h)
    np.testing.assert_allclose(dyn.gravity_torque(th), grad, rtol=1e-7, atol=1e-9)


def test_inverse_is_the_inverse_of_forward(robot: Robot, rng: np.random.Generator) -> None:
    dyn = DeltaDynamics(robot, include_actuator_inertia=True)
    for th, thd, tau, _ in random_states(robot, rng, 6):
        assert rel(dyn.inverse(th, thd, dyn.forward(th, thd, tau)), tau) < 1e-10
        m = dyn.mass_matrix(th)
        np.testing.assert_allclose(m, m.T, atol=1e-14)
        assert np.all(np.linalg.eigvalsh(m) > 0.0)


def test_one_pass_mass_and_bias_equals_the_two_calls(robot: Robot, rng: np.random.Generator) -> None:
    """The controllers' fused call solves the same chain state with the same Pinocchio calls, so
    it must agree to round-off (in fact bit for bit: same operations in the same order)."""
    dyn = DeltaDynamics(robot, include_actuator_inertia=True)
    for th, thd, _, _ in random_states(robot, rng, 10):
        m, h = dyn.mass_and_bias(th, thd)
        np.testing.assert_allclose(m, dyn.mass_matrix(th), rtol=0.0, atol=1e-15)
        np.testing.assert_allclose(h, dyn.bias_torque(th, thd), rtol=1e-15, atol=1e-14)
    with pytest.raises(InputError):
        dyn.mass_and_bias(np.zeros((2, 3)), np.zeros((2, 3)))


def test_actuator_inertia_adds_to_the_diagonal(thesis_robot: Robot) -> None:
    plain, geared = DeltaDynamics(thesis_robot), DeltaDynamics(thesis_robot, include_actuator_inertia=True)
    a = thesis_robot.actuator
    expected = a.gear_ratio**2 * a.rotor_inertia_kg_m2 + a.gear_inertia_kg_m2
    th = np.array([0.1, 0.4, 0.2])
    np.testing.assert_allclose(geared.mass_matrix(th) - plain.mass_matrix(th), expected * np.eye(3),
                               atol=1e-12)


def test_payload_enters_everything(thesis_robot: Robot) -> None:
    payload = 0.5
    base, loaded = DeltaDynamics(thesis_robot), DeltaDynamics(thesis_robot.with_payload(payload))
    cf = ClosedFormDynamics(thesis_robot)
    th, thd = np.array([0.3, 0.6, 0.1]), np.array([1.0, -1.0, 2.0])
    _, jac, jac_dot = cf.jacobians(th, thd)
    g = thesis_robot.gravity_m_s2
    np.testing.assert_allclose(loaded.gravity_torque(th) - base.gravity_torque(th),
                               jac.T @ np.array([0.0, 0.0, payload * g]), rtol=1e-9)
    np.testing.assert_allclose(loaded.mass_matrix(th) - base.mass_matrix(th),
                               payload * jac.T @ jac, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(loaded.coriolis(th, thd) - base.coriolis(th, thd),
                               payload * jac.T @ jac_dot @ thd, rtol=1e-8, atol=1e-12)


def test_linearization_matches_finite_step(thesis_robot: Robot) -> None:
    dyn = DeltaDynamics(thesis_robot)
    th, thd, tau = np.array([0.3, 0.5, 0.2]), np.array([0.5, -0.3, 0.1]), np.array([1.0, -2.0, 0.5])
    a_mat, b_mat = dyn.linearize(th, thd, tau)
    assert a_mat.shape == (6, 6) and b_mat.shape == (6, 3)
    np.testing.assert_allclose(b_mat[3:], np.linalg.inv(dyn.mass_matrix(th)), rtol=1e-12)
    dx, du = np.array([1e-4, -2e-4, 1e-4, 1e-3, 2e-3, -1e-3]), np.array([0.01, -0.02, 0.01])
    f0 = dyn.forward(th, thd, tau)
    f1 = dyn.forward(th + dx[:3], thd + dx[3:], tau + du)
    predicted = (a_mat @ dx + b_mat @ du)[3:]
    assert rel(f1 - f0, predicted) < 1e-3


def test_batches_and_bad_input(thesis_robot: Robot) -> None:
    dyn = DeltaDynamics(thesis_robot)
    th = np.array([[0.1, 0.2, 0.3], [0.5, 0.4, 0.3]])
    out = dyn.forward(th, np.zeros((2, 3)), np.zeros((2, 3)))
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[1], dyn.forward(th[1], np.zeros(3), np.zeros(3)), rtol=0, atol=0)
    assert dyn.mass_matrix(th).shape == (2, 3, 3)
    with pytest.raises(InputError, match="shape"):
        dyn.forward(np.zeros(4), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match="finite"):
        dyn.gravity_torque([0.0, np.nan, 0.0])
    with pytest.raises(InputError):
        dyn.forward(th, np.zeros(3), np.zeros(3))
    with pytest.raises(UnreachableError, match="reachable"):
        dyn.forward([3.0, 0.0, 0.0], np.zeros(3), np.zeros(3))
    with pytest.raises(ParameterError, match="forearm_model"):
        DeltaDynamics(thesis_robot, forearm_model="soft")


def test_loop_closure_of_the_reconstruction(robot: Robot, rng: np.random.Generator) -> None:
    dyn = DeltaDynamics(robot)
    for th, _, _, _ in random_states(robot, rng, 10):
        assert dyn.loop_closure_error(th) < 1e-12


def test_fused_state_equals_the_general_path(robot: Robot, rng: np.random.Generator) -> None:
    dyn = DeltaDynamics(robot)
    ch = dyn.chain
    for th, thd, _, _ in random_states(robot, rng, 5):
        t, td = tuple(th.tolist()), tuple(thd.tolist())
        q, v, p, pd = ch.full_state(t, td)
        pos = ch.positions(t)
        v2, pd2 = ch.velocities(pos, td)
        np.testing.assert_allclose(q, pos[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(v, v2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(p, ch.platform_position(*t), rtol=0, atol=1e-15)
        np.testing.assert_allclose(pd, pd2, rtol=0, atol=1e-13)


def test_kinematics_agree_with_delta_kinematics(robot: Robot, rng: np.random.Generator) -> None:
    """The plant's reconstruction and the closed-form J, J_dot against the kinematics package."""
    from delta_kinematics import DeltaKinematics

    kin = DeltaKinematics.from_robot(robot)
    dyn, cf = DeltaDynamics(robot), ClosedFormDynamics(robot)
    offset = np.array(robot.geometry.tool_offset)
    for th, thd, _, _ in random_states(robot, rng, 8):
        p, pd = dyn.platform_state(th, thd)
        np.testing.assert_allclose(p, kin.forward(th, strict=False) - offset, atol=1e-12)
        _, jac, jac_dot = cf.jacobians(th, thd)
        np.testing.assert_allclose(jac, kin.jacobian(th), atol=1e-10)
        np.testing.assert_allclose(pd, jac @ thd, atol=1e-12)
        np.testing.assert_allclose(jac_dot, kin.jacobian_derivative(th, thd), atol=1e-9)
