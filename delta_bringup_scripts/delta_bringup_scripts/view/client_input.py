"""What a Foxglove client may send the live view, decoded and checked (no ROS graph, no server).

Client publishing (Foxglove's Publish panel, any client with the ``clientPublish`` capability)
is accepted on two topics, encoded ``cdr`` (the ROS 2 wire format, what Foxglove sends to a
server with ROS 2 schemas) or ``json``:

* ``/delta/target`` (``geometry_msgs/msg/Point``, m, base frame): checked as ``delta target``
  checks before it sends (:func:`check_target`: finite, and inside the reach of every arm by
  inverse kinematics within the joint limits), then forwarded to the trajectory node, which plans
  and checks the rest (speeds, torques) and says its verdict on ``/delta/motion_status``;
* ``/delta/motion`` (``std_msgs/msg/String``): one of :data:`MOTIONS`.

Anything else is refused with the reason (:class:`~delta_description.errors.InputError`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from delta_bringup_scripts.view.figure import FloatArray
from delta_description.errors import InputError
from delta_kinematics import DeltaKinematics

TARGET_TOPIC = "/delta/target"
MOTION_TOPIC = "/delta/motion"
#: Motions a client may request (the trajectory node's named motions and ``stop``).
MOTIONS: tuple[str, ...] = ("home", "circle", "pick-place", "stop")
#: Encodings accepted from clients.
ENCODINGS: tuple[str, ...] = ("cdr", "json")


@dataclass(frozen=True)
class ClientRequest:
    """A checked request: a goal (m) for ``/delta/target`` or a motion name for ``/delta/motion``."""

    topic: str
    goal: FloatArray | None = None
    motion: str = ""


def check_target(kin: DeltaKinematics, goal: Any) -> FloatArray:
    """``goal`` as ``delta target`` accepts it: 3 finite numbers (m) with an inverse kinematics
    solution inside the joint limits (returned as an array).

    Raises:
        InputError: not 3 finite numbers. UnreachableError / LimitError: outside the workspace.
    """
    g = np.asarray(goal, dtype=np.float64)
    if g.shape != (3,):
        raise InputError(f"target must be 3 numbers (x, y, z in m), got {g.tolist()}")
    if not np.isfinite(g).all():
        raise InputError(f"target {g.tolist()} m is not finite")
    kin.inverse(g)
    return g


def _decode(topic: str, encoding: str, data: bytes) -> Any:
    """The message on ``topic`` as a ROS message (cdr) or a dict (json)."""
    if encoding == "json":
        try:
            return json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{topic}: not valid JSON: {exc}") from None
    from rclpy.serialization import deserialize_message

    if topic == TARGET_TOPIC:
        from geometry_msgs.msg import Point as cls
    else:
        from std_msgs.msg import String as cls
    try:
        return deserialize_message(data, cls)
    except Exception as exc:  # rclpy raises a bare RuntimeError / TypeError for bad CDR
        raise InputError(f"{topic}: not a CDR-encoded {cls.__module__.split('.')[0]}/msg/{cls.__name__}: "
                         f"{exc}") from None


def _field(msg: Any, name: str) -> Any:
    if isinstance(msg, dict):
        if name not in msg:
            raise InputError(f"message has no field {name!r}: {msg!r}")
        return msg[name]
    return getattr(msg, name)


def client_request(kin: DeltaKinematics, topic: str, encoding: str, data: bytes) -> ClientRequest:
    """Decode and check one client message.

    Raises:
        InputError: a topic or encoding not accepted, a message that does not decode, a motion not
            in :data:`MOTIONS`, a target that is not 3 finite numbers. UnreachableError /
            LimitError: a target outside the workspace.
    """
    if topic not in (TARGET_TOPIC, MOTION_TOPIC):
        raise InputError(f"clients may publish on {TARGET_TOPIC} and {MOTION_TOPIC} only, not {topic!r}")
    if encoding not in ENCODINGS:
        raise InputError(f"{topic}: encoding {encoding!r} is not one of {list(ENCODINGS)}")
    msg = _decode(topic, encoding, data)
    if topic == TARGET_TOPIC:
        try:
            raw = [float(_field(msg, k)) for k in ("x", "y", "z")]
        except (TypeError, ValueError) as exc:
            raise InputError(f"{topic}: x, y, z must be numbers: {exc}") from None
        return ClientRequest(topic, goal=check_target(kin, raw))
    name = str(_field(msg, "data")).strip()
    if name not in MOTIONS:
        raise InputError(f"{topic}: unknown motion {name!r}; known: {list(MOTIONS)}")
    return ClientRequest(topic, motion=name)

