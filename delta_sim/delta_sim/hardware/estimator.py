"""From the drivers' STATUS to a joint reading (pure: fed one STATUS at a time).

* time: the drivers' ``driver_time_us`` (u32, wraps every 71.6 min) unwrapped to seconds;
* angle ``theta_j = direction_j * counts_j * 2 pi / (counts_per_rev_j * gear_ratio_j) + offset_j``
  (the *relative* angle is the same without the offset: what the encoders alone say);
* velocity: backward difference of successive angles over the drivers' timestamps, low-passed by
  ``v_k = v_{k-1} + h / (tau + h) (raw_k - v_{k-1})`` with ``tau = velocity_filter_s``. For a
  velocity ramp the difference lags by half a period and the filter by exactly ``tau``: the delay
  is ``T / 2 + tau`` (3 ms at 500 Hz and the 2 ms default);
* current ``direction * current_ma``, armature volts ``direction * duty * supply``, effort
  ``N K i`` (the motor's joint torque per ampere times the current);
* the back-EMF speed ``(V - R i - L (i - i_prev) / h) / (N K)`` next to the encoder's raw speed,
  for the encoder check of :mod:`delta_sim.hardware.safety`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from delta_sim.backend import JointSample
from delta_sim.hardware import protocol as P
from delta_sim.hardware.actuation import supply_voltage
from delta_sim.hardware.config import SerialConfig
from delta_sim.motor import DCMotor

FloatArray = NDArray[np.float64]
_HOME_SWITCH = int(P.MotorFlag.HOME_SWITCH)  # a plain int: enum operators cost ~2 us each, per motor per STATUS


@dataclass(frozen=True)
class Estimate:
    """What one STATUS says about the joints (arrays ``(3,)``, joint frame).

    Attributes:
        sample: the reading (time = unwrapped driver time, s).
        relative_rad: angles without the offset, rad (what homing works on).
        home_switch: each joint's home switch is pressed.
        interval_s: driver time since the previous STATUS, s (0 for the first after a reset).
        raw_velocity_rad_s: unfiltered backward difference, rad/s (``None`` for the first).
        emf_velocity_rad_s: speed from the armature equation, rad/s (``None`` for the first).
        supply_v: the supply the duty is a fraction of, V.
    """

    sample: JointSample
    relative_rad: FloatArray
    home_switch: tuple[bool, bool, bool]
    interval_s: float
    raw_velocity_rad_s: FloatArray | None
    emf_velocity_rad_s: FloatArray | None
    supply_v: float


class StatusEstimator:
    """Turns each STATUS into an :class:`Estimate` (see the module docstring).

    Args:
        config: counts per revolution, gear ratios, directions, initial offsets, filter constant.
        motor: the motor model (R, L, N K, nominal supply).
    """

    def __init__(self, config: SerialConfig, motor: DCMotor) -> None:
        self.motor = motor
        self.rad_per_count = np.array([2.0 * math.pi / (config.counts_per_rev[j] * config.gear_ratio[j])
                                       for j in range(3)])
        self.direction = np.array(config.direction, dtype=np.float64)
        self.offset_rad = np.array(config.offset_rad, dtype=np.float64)
        self.velocity_filter_s = config.velocity_filter_s
        self._wraps = 0
        self._last_us: int | None = None
        self._prev: tuple[float, FloatArray, FloatArray] | None = None  # (t, relative angle, current)
        self._vel = np.zeros(3)

    def set_offset(self, offset_rad: FloatArray) -> None:
        """New joint angles at zero counts (homing). The velocity is unaffected (it is estimated
        on the relative angles)."""
        self.offset_rad = np.array(offset_rad, dtype=np.float64)

    def restart(self) -> None:
        """Forget the previous STATUS (after a reconnect): the next one starts a new difference.
        The filtered velocity and the time unwrapping are kept."""
        self._prev = None

    def driver_time_s(self, driver_time_us: int) -> float:
        """Unwrap the drivers' u32 microsecond clock (one wrap per backwards step) to seconds."""
        if self._last_us is not None and driver_time_us < self._last_us:
            self._wraps += 1
        self._last_us = driver_time_us
        return ((self._wraps << 32) + driver_time_us) * 1e-6

    def nearby_driver_time_s(self, driver_time_us: int) -> float:
        """Unwrap a timestamp of another frame (a PONG's) taken close to the newest STATUS's, s,
        without changing the STATUS unwrapping (within half a wrap, 35 min, either way)."""
        if self._last_us is None:
            return driver_time_us * 1e-6
        delta = ((driver_time_us - self._last_us + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)
        return ((self._wraps << 32) + self._last_us + delta) * 1e-6

    def update(self, st: P.Status, saturated: bool = False) -> Estimate:
        """The reading of ``st``; ``saturated`` = the last command was clipped (goes into the sample)."""
        t = self.driver_time_s(st.driver_time_us)
        d = self.direction
        counts = np.array([m.counts for m in st.motors], dtype=np.float64)
        rel = d * counts * self.rad_per_count
        supply = supply_voltage(st, self.motor)
        current = d * np.array([m.current_ma for m in st.motors], dtype=np.float64) * 1e-3
        volts = d * np.array([m.duty for m in st.motors], dtype=np.float64) / P.DUTY_SCALE * supply
        m = self.motor
        kn = m.joint_torque_per_amp
        raw: FloatArray | None = None
        emf: FloatArray | None = None
        h = 0.0
        if self._prev is not None and t > self._prev[0]:
            t0, r0, i0 = self._prev
            h = t - t0
            raw = (rel - r0) / h
            tau = self.velocity_filter_s
            self._vel = self._vel + (h / (tau + h)) * (raw - self._vel) if tau > 0.0 else raw
            emf = (volts - m.resistance_ohm * current - m.inductance_h * (current - i0) / h) / kn
        self._prev = (t, rel, current)
        switch = tuple(bool(mm.flags & _HOME_SWITCH) for mm in st.motors)
        # (JointSample copies each array read-only)
        sample = JointSample(t, rel + self.offset_rad, self._vel, kn * current, current, volts, any(switch), saturated)
        return Estimate(sample, rel, (switch[0], switch[1], switch[2]), h, raw, emf, supply)


__all__ = ["Estimate", "StatusEstimator"]
