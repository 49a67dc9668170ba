"""Time scalings: a path parameter ``s(t)`` going from 0 at rest to 1 at rest.

A time scaling turns a geometric path (a straight line in joint or Cartesian space, a
corner blend, ...) into a trajectory. Every scaling here starts and ends at rest
(``s'(0) = s'(T) = 0``) and is evaluated vectorized: ``evaluate(t)`` takes a scalar or an
(N,) array of times in seconds and returns three (N,) arrays ``s, ds/dt, d2s/dt2``. Outside
``[0, T]`` the scaling holds its end values (0 before, 1 after, zero derivatives).

* :class:`CubicTimeScaling` -- ``3 u^2 - 2 u^3`` (the rest-to-rest cubic of thesis eq. 4.5
  with the *corrected* coefficient ``a3 = -2 / T^3``); acceleration jumps at both ends.
* :class:`QuinticTimeScaling` -- ``10 u^3 - 15 u^4 + 6 u^5``: zero velocity and
  acceleration at both ends.
* :class:`TrapezoidalTimeScaling` -- the time-optimal profile under a speed limit and an
  acceleration limit on ``s`` (triangular when the speed limit is never reached).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from delta_description.validation import FloatArray, as_times, positive


class TimeScaling(ABC):
    """A rest-to-rest scaling ``s: [0, T] -> [0, 1]``."""

    @property
    @abstractmethod
    def duration(self) -> float:
        """T, seconds."""

    @abstractmethod
    def _evaluate_inside(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """s, s', s'' for times already clipped into [0, T]."""

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``s``, ``ds/dt`` (1/s) and ``d2s/dt2`` (1/s^2) at times ``t`` (s), each (N,)."""
        times = as_times(t)
        clipped = np.clip(times, 0.0, self.duration)
        s, sd, sdd = self._evaluate_inside(clipped)
        outside = (times < 0.0) | (times > self.duration)
        sd = np.where(outside, 0.0, sd)
        sdd = np.where(outside, 0.0, sdd)
        return s, sd, sdd

    @property
    def peak_rate(self) -> float:
        """max |ds/dt| over the motion, 1/s."""
        return float(np.max(np.abs(self.evaluate(np.linspace(0.0, self.duration, 2001))[1])))

    @property
    def peak_acceleration(self) -> float:
        """max |d2s/dt2| over the motion, 1/s^2."""
        return float(np.max(np.abs(self.evaluate(np.linspace(0.0, self.duration, 2001))[2])))


class _FixedDurationScaling(TimeScaling):
    """A polynomial scaling in ``u = t / T`` fixed by its duration ``T`` alone."""

    def __init__(self, duration_s: float) -> None:
        self._t = positive(duration_s, "duration_s")

    @property
    def duration(self) -> float:
        return self._t


class CubicTimeScaling(_FixedDurationScaling):
    """``s = 3 u^2 - 2 u^3``, ``u = t / T`` (rest to rest, acceleration steps at the ends)."""

    def _evaluate_inside(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        T = self._t
        u = t / T
        return 3 * u**2 - 2 * u**3, (6 * u - 6 * u**2) / T, (6 - 12 * u) / T**2


class QuinticTimeScaling(_FixedDurationScaling):
    """``s = 10 u^3 - 15 u^4 + 6 u^5`` (rest to rest, zero acceleration at the ends)."""

    def _evaluate_inside(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        T = self._t
        u = t / T
        s = u**3 * (10 - 15 * u + 6 * u**2)
        sd = 30 * u**2 * (1 - u) ** 2 / T
        sdd = 60 * u * (1 - u) * (1 - 2 * u) / T**2
        return s, sd, sdd


class TrapezoidalTimeScaling(TimeScaling):
    """Minimum-time ``s`` under ``|s'| <= rate_max`` and ``|s''| <= acceleration_max``.

    Accelerate at ``acceleration_max`` to ``rate_max``, cruise, decelerate; if ``rate_max``
    cannot be reached (``rate_max^2 > acceleration_max``) the profile is triangular with
    peak rate ``sqrt(acceleration_max)``. Units: ``rate_max`` 1/s, ``acceleration_max`` 1/s^2.
    """

    def __init__(self, rate_max: float, acceleration_max: float) -> None:
        v = positive(rate_max, "rate_max")
        a = positive(acceleration_max, "acceleration_max")
        if v * v >= a:  # triangular: never reaches v
            v = math.sqrt(a)
            t_acc = v / a
            t_cruise = 0.0
        else:
            t_acc = v / a
            t_cruise = 1.0 / v - t_acc
        self._v, self._a, self._ta, self._tc = v, a, t_acc, t_cruise
        self._t = 2 * t_acc + t_cruise

    @property
    def duration(self) -> float:
        return self._t

    @property
    def cruise_rate(self) -> float:
        """The top rate actually reached, 1/s."""
        return self._v

    def _evaluate_inside(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        v, a, ta, tc, T = self._v, self._a, self._ta, self._tc, self._t
        t_dec = ta + tc
        acc = t < ta
        dec = t > t_dec
        s = np.where(acc, 0.5 * a * t**2,
                     np.where(dec, 1.0 - 0.5 * a * (T - t) ** 2, 0.5 * a * ta**2 + v * (t - ta)))
        sd = np.where(acc, a * t, np.where(dec, a * (T - t), v))
        sdd = np.where(acc, a, np.where(dec, -a, 0.0))
        return s, sd, sdd


__all__ = ["CubicTimeScaling", "QuinticTimeScaling", "TimeScaling", "TrapezoidalTimeScaling"]
