"""Observer, computed torque, PD+gravity, motor-mode conversion: numbers, limits, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delta_control.controllers import (
    ComputedTorqueController,
    ControllerModel,
    ExtendedStateObserver,
    PDGravityController,
    TorqueToVoltage,
    observer_gain,
)
from delta_control.reference import ReferenceSample
from delta_description import Robot
from delta_description.errors import InputError


class _Meas:
    def __init__(self, q, current=None):
        self.position_rad = np.asarray(q, dtype=float)
        self.current_a = current


def test_observer_poles_and_velocity_from_quantized_positions() -> None:
    dt, w = 1e-3, 200.0
    gain = observer_gain(w, dt)
    f = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
    poles = np.linalg.eigvals((np.eye(3) - np.outer(gain, [1, 0, 0])) @ f)
    np.testing.assert_allclose(np.abs(poles), math.exp(-w * dt), rtol=1e-4)
    # A 1 Hz sine seen through a 1e-4 rad quantizer, true acceleration unknown to the observer
    # (it is the "disturbance"): velocity error well below what differencing gives.
    obs = ExtendedStateObserver(dt, w)
    q_res = 1e-4
    t = np.arange(3000) * dt
    q = 0.2 * np.sin(2 * np.pi * t)
    v = 0.2 * 2 * np.pi * np.cos(2 * np.pi * t)
    est = np.array([obs.update(np.full(3, round(x / q_res) * q_res))[1][0] for x in q])
    err = est[500:] - v[500:]
    assert np.sqrt(np.mean(err**2)) < 0.01  # differencing: ~q_res / dt / sqrt(6) ~ 0.04 rad/s
    diff = np.diff(np.round(q / q_res) * q_res) / dt
    assert np.sqrt(np.mean((diff[500:] - v[501:]) ** 2)) > 3 * np.sqrt(np.mean(err**2))


def test_observer_predicts_a_constant_acceleration_exactly() -> None:
    """On q = q0 + v0 t + a t^2 / 2 (no measurement noise; ``a`` unknown to the observer, so it is
    the disturbance d) the estimate converges (triple pole at exp(-200 dt), 1 s: e^-200) and the
    prediction h ahead is the motion's own Taylor expansion: exact to rounding (1e-12 rad)."""
    dt = 1e-3
    obs = ExtendedStateObserver(dt, 200.0)
    with pytest.raises(InputError, match="update\\(\\) first"):
        obs.predict(0.001)
    q0, v0, a = np.array([0.3, 0.5, 0.7]), np.array([0.2, -0.1, 0.0]), np.array([1.5, -0.5, 2.0])
    for k in range(1001):
        t = k * dt
        theta, _, _ = obs.update(q0 + v0 * t + 0.5 * a * t * t)
    t, h = 1.0, 0.0016
    q, w = obs.predict(h)
    np.testing.assert_allclose(q, q0 + v0 * (t + h) + 0.5 * a * (t + h) ** 2, atol=1e-12)
    np.testing.assert_allclose(w, v0 + a * (t + h), atol=1e-9)
    np.testing.assert_array_equal(obs.predict(0.0)[0], theta)  # the estimate itself, unchanged
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(InputError, match="prediction horizon"):
            obs.predict(bad)


def test_observer_takes_the_interval_of_a_jittery_stream() -> None:
    """Readings taken up to half a period early or late (seeded, 1 kHz nominal) of the same
    constant-acceleration motion: given each reading's time, the update spans the interval (the
    transition is exact for this motion, the gain placed for the interval, on a 1 % grid), so the
    estimate converges as on a regular stream (1e-9 rad/s after 1 s). Taking every interval as the
    period (no times) is what the drivers' jitter cost: the motion of a late reading lands in
    the disturbance estimate. Times one period apart to rounding update as without times, bit for
    bit."""
    dt = 1e-3
    rng = np.random.default_rng(3)
    q0, v0, a = np.array([0.3, 0.5, 0.7]), np.array([0.2, -0.1, 0.0]), np.array([1.5, -0.5, 2.0])
    times = np.arange(1001) * dt + rng.uniform(-0.5, 0.5, 1001) * dt
    timed, untimed = ExtendedStateObserver(dt, 200.0), ExtendedStateObserver(dt, 200.0)
    for t in times:
        q = q0 + v0 * t + 0.5 * a * t * t
        _, w_timed, _ = timed.update(q, float(t))
        _, w_untimed, _ = untimed.update(q)
    t_end = float(times[-1])
    # (poles at exp(-200 h), h ~ 1 ms: after 1 s the start-up error is ~e^-200 of itself and the
    # transition is exact for this motion, so only rounding of ~1 rad/s terms over 1000 updates is left)
    np.testing.assert_allclose(w_timed, v0 + a * t_end, atol=1e-9)
    assert float(np.max(np.abs(w_untimed - (v0 + a * t_end)))) > 1e-2
    regular, plain = ExtendedStateObserver(dt, 200.0), ExtendedStateObserver(dt, 200.0)
    for k in range(200):
        t = k * dt  # (k * dt - (k - 1) * dt differs from dt by rounding)
        q = q0 + v0 * t
        np.testing.assert_array_equal(regular.update(q, t)[1], plain.update(q)[1])


def test_observer_is_stable_over_readings_several_periods_apart() -> None:
    """A loop that fell behind steps its controller once on a reading 5-10 periods after the last
    (250 Hz, the computed-torque observer's 200 rad/s; the loop resets after 10). Started at rest
    on a moving joint, the estimate still converges: the gain is placed for each interval, so the
    poles are at most 0.07 there (the gain of a shorter interval put one at 1.3-4.3 and the estimate
    diverged). After 40 updates the start-up error (~1 rad/s) is below 0.07^40 of itself: only
    rounding is left."""
    dt = 0.004
    rng = np.random.default_rng(11)
    obs = ExtendedStateObserver(dt, 200.0)
    q0, v0 = np.array([0.3, 0.5, 0.7]), np.array([1.0, -0.8, 0.4])
    t = 0.0
    for _ in range(40):
        _, w, d = obs.update(q0 + v0 * t, t)
        t += dt * int(rng.integers(5, 11))
    np.testing.assert_allclose(w, v0, atol=1e-9)
    np.testing.assert_allclose(d, 0.0, atol=1e-7)  # (rad/s^2: the rounding above over ~10 ms)


def test_ctc_torque_is_model_inverse_and_saturates(thesis_robot: Robot) -> None:
    model = ControllerModel(thesis_robot)
    ctc = ComputedTorqueController(model, 1e-3)
    th = np.full(3, 0.35)
    ref = ReferenceSample(0.0, th, np.zeros(3), np.array([1.0, -2.0, 0.5]))
    cmd = ctc.step(0.0, _Meas(th), ref)
    # First step: observer at the measurement, at rest, d = 0 -> tau = M a_ref + G.
    expected = model.inverse(th, np.zeros(3), ref.acceleration)
    np.testing.assert_allclose(cmd.value, expected, rtol=1e-12)
    assert not cmd.saturated.any()
    big = ReferenceSample(0.001, th + 0.3, np.zeros(3), np.zeros(3))
    cmd = ctc.step(0.001, _Meas(th), big)
    assert np.all(np.abs(cmd.value) <= thesis_robot.limits.torque_limit_nm)
    assert cmd.saturated.all()


def _ctc_closed_loop(robot: Robot, prepare_between: bool, kick_at: int | None = None, steps: int = 400,
                     lookahead_s: float = 0.0) -> tuple[np.ndarray, ComputedTorqueController]:
    """A seeded circle-like reference tracked by ctc on the simulated plant (quantized encoders);
    ``prepare_between``: the loop calls prepare() after each command, as the nodes do; ``kick_at``:
    the measurement jumps by 0.01 rad at that step (a push the prediction cannot foresee)."""
    from delta_sim.plant import DeltaPlant

    plant = DeltaPlant(robot, encoder_quantization=True)
    th0 = np.array([0.4, 0.45, 0.5])
    plant.reset(th0)
    ctc = ComputedTorqueController(ControllerModel(robot), 1e-3)
    ctc.lookahead_s = lookahead_s
    taus = []
    sample = plant.read()
    for k in range(steps):
        t = k * 1e-3
        w = 2.0 * np.pi * np.array([1.0, 1.3, 0.7])
        ref = ReferenceSample(t, th0 + 0.05 * np.sin(w * t), 0.05 * w * np.cos(w * t), -0.05 * w * w * np.sin(w * t))
        q = np.array(sample.position_rad) + (0.01 if k == kick_at else 0.0)
        cmd = ctc.step(t, _Meas(q), ref)
        taus.append(cmd.value)
        if prepare_between:
            ctc.prepare()
        sample = plant.step(cmd.value, 1e-3)
    return np.array(taus), ctc


@pytest.mark.parametrize("lookahead_s", [0.0, 0.0015])
def test_ctc_prepare_gives_bit_identical_commands_and_uses_the_prediction(thesis_robot: Robot,
                                                                          lookahead_s: float) -> None:
    """prepare() between steps only moves the model terms' evaluation earlier: the commands are
    bit-identical with or without it. In a quantized closed loop the measurement moves the estimate
    by <= ~5e-5 rad and ~0.01 rad/s (the observer's correction of one encoder count), well inside the
    tolerance, so only the first step (no estimate to predict from) evaluates at the estimate."""
    with_prep, ctc = _ctc_closed_loop(thesis_robot, True, lookahead_s=lookahead_s)
    without, ctc2 = _ctc_closed_loop(thesis_robot, False, lookahead_s=lookahead_s)
    np.testing.assert_array_equal(with_prep, without)
    assert ctc.unprepared_steps == ctc2.unprepared_steps == 1


def test_ctc_beyond_the_prediction_tolerance_evaluates_at_the_estimate(thesis_robot: Robot) -> None:
    """A 0.01 rad jump of the measurement moves the estimate by ~0.45 x 0.01 rad (the observer's
    position gain), 4x the 1e-3 rad tolerance: that step's terms are evaluated at the estimate, and
    its command is the law at the estimate exactly (to rounding, 1e-12 relative)."""
    model = ControllerModel(thesis_robot)
    ctc = ComputedTorqueController(model, 1e-3)
    th = np.array([0.4, 0.45, 0.5])
    hold = ReferenceSample.hold(th)
    for k in range(50):
        ctc.step(k * 1e-3, _Meas(th), hold)
        ctc.prepare()
    assert ctc.unprepared_steps == 1
    kicked = th + 0.01
    cmd = ctc.step(0.05, _Meas(kicked), hold)
    assert ctc.unprepared_steps == 2
    theta, omega, d_hat = ctc.last_state
    v = ctc.kd * (0.0 - omega) + ctc.kp * (th - theta) - d_hat
    m, h = model.mass_and_bias(theta, omega)
    lim = ctc.output_limit
    # the same arithmetic as the law, in another order: rounding only (~1e-16 relative), 1e-12 bound
    np.testing.assert_allclose(cmd.value, np.clip(m @ v + h, -lim, lim), rtol=1e-12, atol=1e-15)
    # the closed loop with a kick: the same commands with or without prepare() too
    a, c1 = _ctc_closed_loop(thesis_robot, True, kick_at=200)
    b, _ = _ctc_closed_loop(thesis_robot, False, kick_at=200)
    np.testing.assert_array_equal(a, b)
    assert c1.unprepared_steps >= 2


def test_ctc_prepare_outside_the_workspace_leaves_the_step_to_refuse(thesis_robot: Robot) -> None:
    """A measurement 3 rad off (a broken encoder) carries the prediction out of the reachable set:
    prepare() must not raise (the loops call it outside their error handling, after the command went
    out); nothing is prepared, and the next step evaluates at its own estimate (or refuses there)."""
    from delta_description.errors import DeltaError

    model = ControllerModel(thesis_robot)
    ctc = ComputedTorqueController(model, 1e-3)
    th = np.array([0.4, 0.45, 0.5])
    hold = ReferenceSample.hold(th)
    ctc.step(0.0, _Meas(th), hold)
    ctc.prepare()
    ctc.step(0.001, _Meas(th + 3.0), hold)
    with pytest.raises(DeltaError):  # the prediction itself is unreachable (what prepare() meets)
        model.rigid_mass_and_bias(*ctc.observer.predict(ctc.dt))
    ctc.prepare()
    assert ctc._prepared is None
    before = ctc.unprepared_steps
    try:
        ctc.step(0.002, _Meas(th + 3.0), hold)
    except DeltaError:
        pass  # refused at the estimate: what the nodes catch and count
    else:
        assert ctc.unprepared_steps == before + 1


def test_pd_gravity_holds_pose_with_gravity_feedforward(thesis_robot: Robot) -> None:
    model = ControllerModel(thesis_robot)
    pdg = PDGravityController(model, 1e-3)
    th = np.full(3, 0.35)
    cmd = pdg.step(0.0, _Meas(th), ReferenceSample.hold(th))
    np.testing.assert_allclose(cmd.value, model.gravity(th), rtol=1e-12)
    assert cmd.value[0] < 0.0  # lifting against gravity (positive theta = down)


def test_torque_to_voltage_static_and_deadbeat(thesis_robot: Robot) -> None:
    from delta_sim.motor import DCMotor

    mot = DCMotor.from_actuator(thesis_robot.actuator)
    inner = PDGravityController(ControllerModel(thesis_robot, include_actuator_inertia=True), 1e-3)
    wrap = TorqueToVoltage(inner, thesis_robot)
    th = np.full(3, 0.35)
    tau = inner.model.gravity(th)
    i_star = tau / (mot.gear_ratio * mot.torque_constant_nm_per_a)
    # At rest with the current already at i*, the deadbeat law reduces to v = R i*.
    cmd = wrap.step(0.0, _Meas(th, current=i_star), ReferenceSample.hold(th))
    assert cmd.kind == "voltage"
    np.testing.assert_allclose(cmd.value, mot.resistance_ohm * i_star, rtol=1e-9)
    # From zero current it must push harder: v = R i* / (1 - exp(-R dt / L)).
    wrap.reset()
    cmd = wrap.step(0.0, _Meas(th, current=np.zeros(3)), ReferenceSample.hold(th))
    a = math.exp(-mot.resistance_ohm * 1e-3 / mot.inductance_h)
    np.testing.assert_allclose(cmd.value, mot.resistance_ohm * i_star / (1 - a), rtol=1e-9)


def test_motor_mode_leaves_the_deadbeat_law_while_the_lookahead_is_long(thesis_robot: Robot) -> None:
    """The deadbeat current law is off once the running mean of the look-ahead passes 0.6 periods
    and back on below 0.45 (hysteresis); off, the command from zero current is the static inverse
    v = R i* (what a 1.5 ms delay at 1 kHz needs: scripted-time runs in delta bench hw-delay)."""
    from delta_control.controllers.motor import DEADBEAT_MAX_LOOKAHEAD, LOOKAHEAD_SMOOTHING
    from delta_sim.motor import DCMotor

    mot = DCMotor.from_actuator(thesis_robot.actuator)
    dt = 1e-3
    wrap = TorqueToVoltage(PDGravityController(ControllerModel(thesis_robot, include_actuator_inertia=True), dt),
                           thesis_robot)
    assert not wrap.predicts and wrap.deadbeat  # PD + gravity does not predict; the law is on at first
    th = np.full(3, 0.35)
    i_star = wrap.inner.model.gravity(th) / (mot.gear_ratio * mot.torque_constant_nm_per_a)  # type: ignore[attr-defined]
    meas, ref = _Meas(th, current=np.zeros(3)), ReferenceSample.hold(th)
    wrap.lookahead_s = 1.5e-3
    # the running mean m_k = 1.5 ms (1 - (1 - w)^k) passes 0.6 ms after k = ln(1 - 0.4) / ln(1 - w) steps
    k_off = math.ceil(math.log(1.0 - DEADBEAT_MAX_LOOKAHEAD / 1.5) / math.log(1.0 - LOOKAHEAD_SMOOTHING))
    for _ in range(k_off - 1):
        wrap.step(0.0, meas, ref)
    assert wrap.deadbeat
    cmd = wrap.step(0.0, meas, ref)
    assert not wrap.deadbeat
    np.testing.assert_allclose(cmd.value, mot.resistance_ohm * i_star, rtol=1e-9)  # at rest: no back-EMF
    wrap.lookahead_s = 0.0
    for _ in range(200):  # the mean decays below 0.45 ms: the law comes back
        wrap.step(0.0, meas, ref)
    assert wrap.deadbeat


def test_controllers_reject_bad_measurements(thesis_robot: Robot) -> None:
    ctc = ComputedTorqueController(ControllerModel(thesis_robot), 1e-3)
    ref = ReferenceSample.hold(np.full(3, 0.35))
    with pytest.raises(InputError, match="finite"):
        ctc.step(0.0, _Meas([np.nan, 0.3, 0.3]), ref)
    with pytest.raises(InputError, match="shape"):
        ctc.step(0.0, _Meas([0.3, 0.3]), ref)
