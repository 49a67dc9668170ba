"""The controller family: one interface for PID, PD+gravity, computed torque and MPC.

A controller is a discrete-time state machine stepped once per control period ``dt``:
``reset()`` forgets its state; ``step(t, measurement, reference)`` takes the *measured*
joint positions (encoder-quantized, rad) and the :class:`~delta_control.reference.ReferenceSample`
and returns a :class:`Command` (joint torques in N m, or armature voltages in V). Velocities
are never read from the plant: each controller estimates them from the measured positions
(the PID's filtered derivative, or the extended state observer of
:mod:`delta_control.controllers.observer`). Stepping is deterministic: the same sequence of
inputs gives bit-identical outputs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from delta_control.reference import ReferenceSample
from delta_description.errors import InputError
from delta_description.validation import BoolArray, FloatArray

CommandKind = Literal["torque", "voltage"]


#: What a controller reads from the robot: a ``delta_sim.JointSample`` (or anything with the
#: measured joint angles (3,), rad, as ``position_rad`` or ``position``). Controllers ignore
#: the sample's ``velocity_rad_s``: for an encoder it is the backward difference of quantized
#: angles (one count per ms is ~0.1 rad/s of noise), so each controller estimates it itself.
JointMeasurement = Any


@dataclass(frozen=True, eq=False)
class Command:
    """A controller's output for one control period.

    Attributes:
        value: (3,) joint torques (N m) or armature voltages (V), already saturated.
        kind: ``"torque"`` or ``"voltage"``.
        saturated: (3,) True where the output was clipped at its limit.
        fallback: True when the controller could not compute its nominal law (e.g. the MPC
            solver failed) and returned its safe command instead; ``note`` says why.
        solve_time_s: wall time of the QP update + solve in this step (MPC only), s.
            Measured, never used in the computation (determinism).
        iterations: solver iterations (MPC only).
        compute_time_s: wall time of the whole controller step (MPC only), s; measured only.
    """

    value: FloatArray
    kind: CommandKind
    saturated: BoolArray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    fallback: bool = False
    note: str = ""
    solve_time_s: float | None = None
    iterations: int | None = None
    compute_time_s: float | None = None


def measured_position(measurement: Any) -> FloatArray:
    """The measured joint angles (``position_rad`` or ``position``) as a finite (3,) array."""
    raw = getattr(measurement, "position_rad", None)
    if raw is None:
        raw = getattr(measurement, "position", None)
    if raw is None:
        raise InputError(f"measurement {type(measurement).__name__} has no position_rad/position")
    q = np.asarray(raw, dtype=np.float64)
    if q.shape != (3,):
        raise InputError(f"measured position must have shape (3,), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(f"measured position must be finite, got {q!r}")
    return q


class Controller(ABC):
    """Base class of the joint controllers.

    Attributes:
        dt: control period, s.
        kind: what :meth:`step` outputs (``"torque"`` or ``"voltage"``).
        predicts, lookahead_s: see the attributes.
        output_limit: (3,) symmetric saturation of the output (N m or V).
    """

    dt: float
    kind: CommandKind
    output_limit: FloatArray
    #: the controller can act for a later instant than its measurement (:attr:`lookahead_s`)
    predicts: bool = False
    #: its state estimate spans the real time between two steps (the ``t`` of :meth:`step`): a
    #: loop that lost readings steps it once on the next one, not once per lost period
    spans_intervals: bool = False
    #: how long after the measurement the command takes effect, s (a real-time loop's
    #: measurement-to-actuation delay; 0 in simulation). A controller that :attr:`predicts` steps
    #: its law on its state estimate carried forward by this much; the caller then gives it the
    #: reference for that instant. Others ignore it.
    lookahead_s: float = 0.0

    @abstractmethod
    def reset(self) -> None:
        """Forget all internal state (integrators, filters, observers, warm starts)."""

    @abstractmethod
    def step(self, t: float, measurement: JointMeasurement, reference: ReferenceSample) -> Command:
        """One control period: measured positions + reference -> saturated command."""

    def prepare(self) -> None:
        """Compute now what the next :meth:`step` needs and its measurement cannot change.

        A loop calls it after sending a command, while it waits for the next measurement (in
        lockstep the plant is stepping then), so that work leaves the measurement-to-command path.
        Optional and deterministic: :meth:`step` does the same itself when it was not called, so
        the commands are bit-identical either way. Nothing to do by default.
        """
        return None

    def saturate(self, raw: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Clip ``raw`` to ``+/- output_limit``; NaN becomes 0 (never emitted). Returns (value, saturated)."""
        raw = np.where(np.isfinite(raw), raw, 0.0)
        value = np.clip(raw, -self.output_limit, self.output_limit)
        return value, np.abs(raw) > self.output_limit


__all__ = ["Command", "CommandKind", "Controller", "JointMeasurement", "measured_position"]
