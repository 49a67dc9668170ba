"""Per-joint PID in the parallel form the thesis tuned in Simulink, discretized exactly.

Continuous law (thesis sections 5.7, 5.9, 5.13)::

    C(s) = Kp + Ki / s + Kd N s / (s + N)

Discretization at the control period ``dt`` (step-invariant, i.e. zero-order-hold
equivalent: with an error held constant over each period -- which is what a sampled
controller sees -- the discrete output equals the continuous one at every sample instant):

* integral: ``I[k+1] = I[k] + Ki dt e[k]`` (exact for a held input);
* derivative: ``Kd N s / (s + N) = Kd N (1 - N / (s + N))``; the first-order low-pass
  ``N / (s + N)`` has the exact ZOH form ``x[k+1] = a x[k] + (1 - a) e[k]`` with
  ``a = exp(-N dt)``, and ``D[k] = Kd N (e[k] - x[k])``.

Unlike forward Euler (pole ``1 - N dt``, unstable for ``N dt > 2``, e.g. table 5.6's
``N = 2000`` at 1 kHz) or Tustin (pole ``(1 - N dt / 2) / (1 + N dt / 2)``, ringing for
``N dt > 2``), the pole ``exp(-N dt)`` is always in (0, 1).

Anti-windup: *clamping* (conditional integration, Simulink's "clamping"): the integrator
holds while the output is saturated and the error would drive it further into saturation.
``"back-calculation"`` (integrator bleeds ``(u_sat - u) / T_t``) and ``"none"`` are options.
The output is saturated at ``output_limit`` (N m, or V in motor mode).

The derivative acts on the error by default (the thesis's form, with its set-point kick) or
on the measurement (``derivative_on="measurement"``). The filter state starts at the first
signal it sees (no kick at start-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from delta_control.controllers.base import Command, CommandKind, Controller, JointMeasurement, measured_position
from delta_control.reference import ReferenceSample
from delta_description.errors import ParameterError
from delta_description.validation import FloatArray, per_joint, positive

AntiWindup = Literal["clamping", "back-calculation", "none"]


@dataclass(frozen=True)
class PIDGains:
    """Per-joint PID gains (each a (3,) tuple; a scalar is copied to all joints).

    Units in torque mode: ``kp`` N m/rad, ``ki`` N m/(rad s), ``kd`` N m s/rad; in motor mode
    the same with V instead of N m. ``n``: derivative filter coefficient, rad/s.
    """

    kp: Any
    ki: Any
    kd: Any
    n: Any = 1000.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, tuple(per_joint(getattr(self, name), f"gains.{name}",
                                                           non_negative=True).tolist()))
        object.__setattr__(self, "n", tuple(per_joint(self.n, "gains.n", positive=True).tolist()))

    def arrays(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        return np.array(self.kp), np.array(self.ki), np.array(self.kd), np.array(self.n)


class PIDController(Controller):
    """Independent-joint PID (see the module docstring).

    Args:
        gains: the gains.
        dt: control period, s.
        output_limit: saturation, scalar or (3,), N m (torque) or V (voltage).
        kind: ``"torque"`` or ``"voltage"`` (what the output means).
        anti_windup: ``"clamping"``, ``"back-calculation"`` or ``"none"``.
        tracking_time_s: back-calculation time constant ``T_t`` (default ``sqrt(Td Ti)``
            where defined, else ``dt * 10``).
        derivative_on: ``"error"`` or ``"measurement"``.
        integrator_initial: (3,) initial integrator output (e.g. the holding torque, for a
            bumpless start at an equilibrium), same units as the output.
    """

    def __init__(self, gains: PIDGains, dt: float, output_limit: Any, kind: CommandKind = "torque",
                 anti_windup: AntiWindup = "clamping", tracking_time_s: float | None = None,
                 derivative_on: Literal["error", "measurement"] = "error",
                 integrator_initial: Any = 0.0) -> None:
        self.gains = gains
        self.dt = positive(dt, "dt")
        self.output_limit = per_joint(output_limit, "output_limit", positive=True)
        if kind not in ("torque", "voltage"):
            raise ParameterError(f"kind must be 'torque' or 'voltage', got {kind!r}")
        self.kind = kind
        if anti_windup not in ("clamping", "back-calculation", "none"):
            raise ParameterError(f"anti_windup must be clamping, back-calculation or none, got {anti_windup!r}")
        self.anti_windup = anti_windup
        if derivative_on not in ("error", "measurement"):
            raise ParameterError(f"derivative_on must be 'error' or 'measurement', got {derivative_on!r}")
        self.derivative_on = derivative_on
        self._kp, self._ki, self._kd, n = gains.arrays()
        self._a = np.exp(-n * self.dt)
        self._kdn = self._kd * n
        if tracking_time_s is None:
            safe_ki = np.where(self._ki > 0, self._ki, 1.0)
            tt = np.where((self._ki > 0) & (self._kd > 0), np.sqrt(self._kd / safe_ki), 0.0)
            self._tt = np.where(tt > 0, tt, 10.0 * self.dt)
        else:
            self._tt = np.full(3, positive(tracking_time_s, "tracking_time_s"))
        self._i0 = per_joint(integrator_initial, "integrator_initial")
        self.reset()

    def reset(self) -> None:
        self._integral = self._i0.copy()
        self._filt: FloatArray | None = None
        self.last_unsaturated = np.zeros(3)

    def _law(self, e: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(P + D terms, derivative signal) at this step; advances the derivative filter."""
        sig = e if self.derivative_on == "error" else -q
        if self._filt is None:
            self._filt = sig.copy()
        d = self._kdn * (sig - self._filt)
        self._filt = self._a * self._filt + (1.0 - self._a) * sig
        return self._kp * e + d, d

    def compute(self, error: FloatArray, position: FloatArray, feedforward: FloatArray | None = None) -> Command:
        """One step from an error (3,) (reference - measured, rad) and the measured position."""
        pd, _ = self._law(error, position)
        raw = pd + self._integral
        if feedforward is not None:
            raw = raw + feedforward
        value, sat = self.saturate(raw)
        self.last_unsaturated = raw
        if self.anti_windup == "clamping":
            pushing = sat & (np.sign(error) == np.sign(raw))
            self._integral = np.where(pushing, self._integral, self._integral + self._ki * self.dt * error)
        elif self.anti_windup == "back-calculation":
            self._integral = self._integral + self.dt * (self._ki * error + (value - raw) / self._tt)
        else:
            self._integral = self._integral + self._ki * self.dt * error
        return Command(value, self.kind, sat)

    def step(self, t: float, measurement: JointMeasurement, reference: ReferenceSample) -> Command:
        q = measured_position(measurement)
        return self.compute(reference.position - q, q)

    @property
    def integral(self) -> FloatArray:
        """Current integrator output (3,), output units."""
        return self._integral.copy()

    @staticmethod
    def derivative_pole(n: float, dt: float) -> float:
        """Pole of the discretized derivative filter, ``exp(-N dt)``."""
        return math.exp(-n * dt)


__all__ = ["AntiWindup", "PIDController", "PIDGains"]
