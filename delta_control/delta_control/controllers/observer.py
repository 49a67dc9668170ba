"""Extended state observer: joint velocity and lumped disturbance from quantized positions.

The model-based controllers (computed torque, MPC) need the joint velocity, but the plant
only gives encoder-quantized positions; differencing those at 1 kHz turns one count
(~1e-4 rad) into 0.1 rad/s of noise. They also need integral action against model error
and payload. Both come from one observer per joint on the feedback-linearized model::

    theta_ddot = a_model + d,        d_dot = 0 (random walk)

where ``a_model`` is the acceleration the controller's own model predicts for the torque it
applied, and ``d`` lumps everything the model gets wrong (mass error, payload, friction
error, quantization, ...), rad/s^2. Discretized exactly at ``dt`` (state
``x = [theta, omega, d]``)::

    x[k+1] = F x[k] + G a_model[k],   F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]],
    G = [dt^2/2, dt, 0],              y[k] = theta_measured[k]

as a current (filtered) estimator: predict, then correct with ``L (y - theta_predicted)``. Given the
readings' times, ``dt`` is the real interval since the last one (a jittery stream), with ``L``
placed for it (:meth:`ExtendedStateObserver.update`).
``L`` puts all three poles of ``(I - L H) F`` at ``z = exp(-bandwidth dt)`` (Ackermann's
formula on the dual system), so one parameter, the bandwidth in rad/s, sets the trade-off
between noise (quantization) and lag. The estimate ``d_hat`` is subtracted from the
controller's virtual input: that is the integral action (an ADRC-style disturbance
rejection), and it is what keeps the circle accurate with a 20 % mass error and a payload.
"""

from __future__ import annotations

import math

import numpy as np

from delta_description.errors import InputError
from delta_description.validation import FloatArray, positive

#: An interval within this fraction of the period is the period (the rounding of the times).
PERIOD_ROUNDING = 1e-9
#: The shortest interval the gain is placed for, in periods (a shorter one takes this one's gain:
#: still stable, the poles stay inside the unit circle).
MIN_INTERVAL_FRACTION = 0.25
#: Gains for intervals up to this many periods are cached (a longer one is computed for itself; a
#: control loop resets its controller after a gap well below this).
MAX_CACHED_INTERVAL_PERIODS = 64.0


def step_interval(t: float | None, last: float | None, dt: float) -> float:
    """The time a step at ``t`` spans since the one at ``last`` (s): that interval, or the period
    ``dt`` where a time is not given, the times do not advance, or the two differ by rounding only
    (:data:`PERIOD_ROUNDING`: a regular stream is stepped as without times, bit for bit)."""
    if t is None or last is None:
        return dt
    h = float(t) - last
    if not (math.isfinite(h) and h > 0.0) or abs(h - dt) <= PERIOD_ROUNDING * dt:
        return dt
    return h


def observer_gain(bandwidth_rad_s: float, dt: float) -> FloatArray:
    """Current-estimator gain L (3,) placing the poles of (I - L H) F at exp(-bandwidth dt)."""
    w = positive(bandwidth_rad_s, "bandwidth_rad_s")
    h = positive(dt, "dt")
    f = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    c = np.array([[1.0, 0.0, 0.0]])
    z = math.exp(-w * h)
    # Predictor gain Lp for F - Lp C via Ackermann on (F^T, C^T): Lp = phi(F) O^-1 e3,
    # phi(s) = (s - z)^3, O = [C; C F; C F^2].
    eye = np.eye(3)
    phi = (f - z * eye) @ (f - z * eye) @ (f - z * eye)
    obs = np.vstack([c, c @ f, c @ f @ f])
    lp = phi @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))
    # Current estimator: F (I - L C) = F - (F L) C, so L = F^-1 Lp.
    gain: FloatArray = np.linalg.solve(f, lp)
    return gain


class ExtendedStateObserver:
    """Three decoupled joint observers (see the module docstring).

    Args:
        dt: sample period, s.
        bandwidth_rad_s: observer bandwidth (triple pole), rad/s.
        estimate_disturbance: if False, ``d`` is held at 0 (a plain position/velocity observer).
    """

    def __init__(self, dt: float, bandwidth_rad_s: float = 150.0, estimate_disturbance: bool = True) -> None:
        self.dt = positive(dt, "dt")
        self.bandwidth = positive(bandwidth_rad_s, "bandwidth_rad_s")
        self.estimate_disturbance = bool(estimate_disturbance)
        self.gain = self._gain_for(self.dt)
        self._gains: dict[int, FloatArray] = {}  # off-period gains by interval in % of dt
        self.reset()

    def reset(self) -> None:
        self._x: FloatArray | None = None  # (3, 3): rows theta, omega, d; columns joints
        self._pending = np.zeros(3)
        self._t: float | None = None  # time of the last update, s (when given)
        #: the interval the last update spanned, s (the period when not given times)
        self.last_interval_s = self.dt

    def _interval(self, t: float | None) -> tuple[float, FloatArray]:
        """The step and the gain for an update at ``t``: the time since the last update
        (:func:`step_interval`), with the gain placed for it, for the nearest 1 % of the period (no
        shorter than :data:`MIN_INTERVAL_FRACTION` periods; cached up to
        :data:`MAX_CACHED_INTERVAL_PERIODS`; the period's own gain at 100 %). Taking every interval
        as the period misplaced the motion of a late reading in the disturbance estimate (scripted,
        emulated boards polled up to 2 ms late at 250 Hz: circle RMS 1.6 mm, 0.034 mm with the
        intervals). The gain must be placed for the interval it is used over: a gain placed for a
        shorter one is unstable there (the 4-period gain, bandwidth 200 rad/s at 250 Hz: error x1.3
        per update over 6 periods, x4.3 over 10; with the gain for the interval, 0.07 or less)."""
        last, self._t = self._t, t
        h = step_interval(t, last, self.dt)
        self.last_interval_s = h
        k = round(max(h, MIN_INTERVAL_FRACTION * self.dt) / self.dt * 100)
        if k == 100:
            return h, self.gain
        gain = self._gains.get(k)
        if gain is None:
            gain = self._gain_for(k * self.dt / 100)
            if k <= MAX_CACHED_INTERVAL_PERIODS * 100:
                self._gains[k] = gain
        return h, gain

    def _gain_for(self, h: float) -> FloatArray:
        if self.estimate_disturbance:
            return observer_gain(self.bandwidth, h)
        z = math.exp(-self.bandwidth * h)  # two-state observer, double pole
        f = np.array([[1.0, h], [0.0, 1.0]])
        phi = (f - z * np.eye(2)) @ (f - z * np.eye(2))
        obs = np.array([[1.0, 0.0], [1.0, h]])
        lp = phi @ np.linalg.solve(obs, np.array([0.0, 1.0]))
        return np.append(np.linalg.solve(f, lp), 0.0)

    @property
    def initialized(self) -> bool:
        return self._x is not None

    def update(self, measured_position: FloatArray, t: float | None = None
               ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Fold in the measurement taken at ``t`` (s; ``None``: one period after the last);
        returns (theta_hat, omega_hat, d_hat), each (3,). The prediction spans the period, or the
        time since the last update where that is off the period (:meth:`_interval`).

        The first call initializes the estimate at the measurement, at rest, with d = 0.
        """
        y = measured_position
        h, gain = self._interval(t)
        if self._x is None:
            self._x = np.vstack([y, np.zeros(3), np.zeros(3)])
        else:
            x = self._x
            a = self._pending
            pred = np.vstack([x[0] + h * x[1] + 0.5 * h * h * (x[2] + a),
                              x[1] + h * (x[2] + a),
                              x[2]])
            innov = y - pred[0]
            self._x = pred + np.outer(gain, innov)
        return self._x[0].copy(), self._x[1].copy(), self._x[2].copy()

    def predict(self, horizon_s: float) -> tuple[FloatArray, FloatArray]:
        """(theta, omega) ``horizon_s`` after the last :meth:`update`, each (3,): the estimate carried
        forward with the acceleration of the command still applied (the last
        :meth:`set_applied_acceleration`) plus ``d_hat``. Does not change the estimate.

        Raises:
            InputError: no :meth:`update` yet, or ``horizon_s`` negative or not finite.
        """
        h = float(horizon_s)
        if not (math.isfinite(h) and h >= 0.0):
            raise InputError(f"prediction horizon must be finite and >= 0 s, got {horizon_s!r}")
        if self._x is None:
            raise InputError("the observer has no estimate to predict from: update() first")
        x = self._x
        acc = x[2] + self._pending
        return x[0] + h * x[1] + 0.5 * h * h * acc, x[1] + h * acc

    def set_applied_acceleration(self, model_acceleration: FloatArray) -> None:
        """The acceleration (3,) rad/s^2 the controller's model expects from the command it is
        about to apply (held for the coming period); used by the next :meth:`update`."""
        self._pending = np.where(np.isfinite(model_acceleration), model_acceleration, 0.0)

    def preload_disturbance(self, d: FloatArray) -> None:
        """Set the disturbance estimate (3,) rad/s^2 (e.g. to a known offset)."""
        if self._x is not None:
            self._x[2] = d


__all__ = ["MAX_CACHED_INTERVAL_PERIODS", "MIN_INTERVAL_FRACTION", "PERIOD_ROUNDING", "ExtendedStateObserver",
           "observer_gain", "step_interval"]
