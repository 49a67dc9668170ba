"""The one interface shared by the simulated plant and the hardware bridge.

A controller (or a ROS plant node, or the deterministic in-process runner) talks to the joints
through :class:`JointBackend` only, so switching simulation for hardware is one word::

    backend: JointBackend = DeltaPlant(robot, mode="torque")   # or a serial bridge
    sample = backend.reset(theta0)
    while running:
        sample = backend.step(controller(sample), dt=0.001)     # once per control period

Every call returns a :class:`JointSample`: what the joints' sensors report (measured angles,
i.e. encoder-quantized), not the simulator's true state.

A backend whose readings come on their own clock (the serial drivers stream a STATUS every
period) is also a :class:`StreamingBackend`: besides the blocking :meth:`JointBackend.step` it
sends a command at once (:meth:`StreamingBackend.send`), hands out every reading that arrived
(:meth:`StreamingBackend.drain`) and calls a listener on its I/O thread after each one, which is
what an event-driven node (or an in-loop controller) needs. A node tells the two apart with
``isinstance``; nothing is probed with ``getattr``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delta_description import JOINT_NAMES
from delta_description.errors import InputError

BackendMode = Literal["torque", "motor"]
BACKEND_MODES: tuple[str, ...] = ("torque", "motor")


@dataclass(frozen=True)
class JointSample:
    """One reading of the three shoulder joints (arrays are read-only, shape ``(3,)``).

    Attributes:
        time_s: time of the reading, s (simulated time for the plant).
        position_rad: measured joint angles, rad (encoder-quantized, with noise if enabled).
        velocity_rad_s: measured joint rates, rad/s (for an encoder: the backward difference
            of successive measured angles over the last step).
        effort_nm: torque applied at each joint by its drive, N m (torque mode: the saturated
            command; motor mode: gear ratio x torque constant x current).
        current_a: armature currents, A (motor mode; ``None`` in torque mode).
        voltage_v: applied (saturated) armature voltages, V (motor mode; ``None`` otherwise).
        hit_limit: a joint was beyond its limit (in a hard stop) during the last step.
        saturated: the last command was clipped (torque limit or supply voltage).
    """

    time_s: float
    position_rad: NDArray[np.float64]
    velocity_rad_s: NDArray[np.float64]
    effort_nm: NDArray[np.float64]
    current_a: NDArray[np.float64] | None = None
    voltage_v: NDArray[np.float64] | None = None
    hit_limit: bool = False
    saturated: bool = False

    def __post_init__(self) -> None:
        for name in ("position_rad", "velocity_rad_s", "effort_nm", "current_a", "voltage_v"):
            v = getattr(self, name)
            if v is None or (type(v) is np.ndarray and v.dtype == np.float64
                             and not v.flags.writeable and v.shape == (3,)):
                continue
            arr = np.array(v, dtype=np.float64)  # a private copy, then read-only
            if arr.shape != (3,):
                raise InputError(f"JointSample.{name} must have shape (3,), got {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


@dataclass(frozen=True)
class BackendHealth:
    """How a backend is doing, for ``/diagnostics``.

    Attributes:
        level: 0 = OK, 1 = WARN, 2 = ERROR (the ``diagnostic_msgs/DiagnosticStatus`` levels).
        message: one line: what is wrong (or "running").
        values: ``(key, value)`` pairs: counters and states.
        can_command: commands sent now would reach the joints (hardware: link up, drivers
            enabled, joints referenced); the simulator always can.
    """

    level: int = 0
    message: str = "running"
    values: tuple[tuple[str, str], ...] = ()
    can_command: bool = True


class JointBackend(ABC):
    """Three actuated shoulder joints: reset, then one :meth:`step` per control period.

    ``mode`` fixes what a command means: ``"torque"`` = joint torques, N m; ``"motor"`` =
    armature voltages, V. Implementations saturate commands (and say so in the sample), and
    raise :class:`~delta_description.errors.InputError` on NaN/inf, wrong shapes or a
    non-positive ``dt`` without changing their state.
    """

    #: Joint names, in the order of every array.
    joint_names: tuple[str, ...] = JOINT_NAMES

    @property
    @abstractmethod
    def mode(self) -> BackendMode:
        """``"torque"`` or ``"motor"``."""

    @abstractmethod
    def reset(self, theta: ArrayLike, theta_dot: ArrayLike | None = None) -> JointSample:
        """Start at joint angles ``theta`` (rad) and rates ``theta_dot`` (rad/s, default 0)."""

    @abstractmethod
    def step(self, command: ArrayLike, dt: float) -> JointSample:
        """Apply ``command`` (3,) for ``dt`` seconds and return the reading at the end."""

    @abstractmethod
    def read(self) -> JointSample:
        """The latest reading, without advancing time."""

    @abstractmethod
    def health(self) -> BackendHealth:
        """Link and driver health, and the counters a node reports on ``/diagnostics``."""

    @abstractmethod
    def close(self) -> None:
        """Release resources (serial port, threads); the simulator has none to release."""


#: ``listener(sample, taken_s)``: called on the backend's I/O thread after each reading; ``taken_s``
#: is when the reading was taken, on the caller's monotonic clock (the backend's best estimate:
#: the drivers' own timestamp mapped onto that clock, or the receive time).
SampleListener = Callable[[JointSample, float], None]


class StreamingBackend(JointBackend):
    """A backend that produces readings on its own clock (see the module docstring).

    :meth:`JointBackend.step` is then "send ``command``, wait for the reading ``dt`` later,
    return it" (for a fixed-rate loop that owns the thread). An event-driven caller instead
    uses :meth:`send` when a command exists and :meth:`drain` / the listener when readings come.
    """

    @abstractmethod
    def send(self, command: ArrayLike) -> bool:
        """Apply ``command`` (3,) from now on, at once; ``False`` if commanding is not allowed now
        (not referenced, link down, stale status, latched fault), in which case nothing is sent.

        Raises:
            InputError: NaN/inf or a wrong shape (nothing is sent).
        """

    @abstractmethod
    def drain(self) -> list[tuple[float, JointSample]]:
        """``(time the reading was taken, s on the caller's monotonic clock, sample)`` of every
        reading since the last call, oldest first (see :data:`SampleListener`)."""

    def downlink_s(self) -> float:
        """How long a command takes from :meth:`send` to the joints, s (best estimate; 0 if unknown)."""
        return 0.0

    @abstractmethod
    def set_listener(self, listener: SampleListener | None) -> None:
        """Call ``listener`` on the I/O thread after each new reading (``None`` = stop). It is
        called without any lock of the backend held (it may call :meth:`send`, :meth:`hold`)."""

    @abstractmethod
    def hold(self, position_rad: ArrayLike | None = None) -> None:
        """Hold the joints at ``position_rad`` (3,) (default: where they are) on the backend's own
        clock, without the caller, until :meth:`release`; :meth:`send` returns ``False`` meanwhile."""

    @abstractmethod
    def release(self) -> None:
        """Stop holding: commands from :meth:`send` apply again."""

    @abstractmethod
    def disable(self) -> None:
        """Stop driving the joints (hardware: the drivers brake); :meth:`release` does not undo it."""


__all__ = ["BACKEND_MODES", "BackendHealth", "BackendMode", "JointBackend", "JointSample", "SampleListener",
           "StreamingBackend"]
