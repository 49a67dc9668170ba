"""``sensor_msgs/JointState`` as CDR bytes, for the per-tick hot path.

Building a JointState message object, having rclpy convert it field by field to C, and the
reverse on the subscriber, cost ~40 us per message here (``delta bench ros`` profile, 2-core
machine), several times the DDS write itself. The plant and the controller exchange one
JointState each way per tick, so they publish pre-serialized bytes (:func:`encode_joint_state`,
``Publisher.publish(bytes)``) and take raw bytes (``create_subscription(..., raw=True)``) decoded
by :func:`decode_joint_state`.

The bytes are standard ROS 2 CDR (XCDR1, little endian; what ``rclpy.serialization`` writes, but
with zeroed padding), so every other subscriber (recorders, Foxglove, ``ros2 topic echo``) sees an
ordinary JointState. The decoder takes the fast path for the layout this suite sends (empty
``frame_id``, the names ``shoulder_1..3`` in order) and falls back to rclpy's deserializer and
:func:`delta_description.ros.convert.joint_state_arrays` for anything else (other name order,
frame ids, big-endian data), with the same validation and the same errors.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from delta_description.errors import InputError
from delta_description.robot import JOINT_NAMES
from delta_description.ros.convert import FloatArray, joint_state_arrays

NS = 1_000_000_000
#: CDR encapsulation header: XCDR1, little endian.
_ENCAPSULATION = b"\x00\x01\x00\x00"


def _string(s: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at data ``offset`` (4-aligned): length (with NUL), bytes, NUL; then padding to 4."""
    raw = s.encode() + b"\x00"
    out = struct.pack("<I", len(raw)) + raw
    pad = -(offset + len(out)) % 4
    return out + b"\x00" * pad, offset + len(out) + pad


def _names_block() -> bytes:
    """``frame_id = ""`` and ``name = JOINT_NAMES``, from data offset 8 (after the stamp)."""
    out, offset = _string("", 8)
    block = out + struct.pack("<I", len(JOINT_NAMES))
    offset += 4
    for n in JOINT_NAMES:
        raw, offset = _string(n, offset)
        block += raw
    return block


_BLOCK = _names_block()
#: Data offset (after the encapsulation header) where ``position``'s length is.
_SEQ0 = 8 + len(_BLOCK)
if _SEQ0 % 4:  # pragma: no cover - a property of the fixed names
    raise RuntimeError("JointState layout: the names block must end 4-aligned")


def _layout(present: tuple[bool, bool, bool]) -> struct.Struct:
    """The struct of the three double sequences (3 entries when present, else empty) from
    ``_SEQ0``: a uint32 length, padding to 8 when entries follow, the doubles."""
    fmt = "<"
    offset = _SEQ0
    for has in present:
        fmt += "I"
        offset += 4
        if has:
            pad = -offset % 8
            fmt += "x" * pad + "3d"
            offset += pad + 24
    return struct.Struct(fmt)


_LAYOUTS = {p: _layout(p) for p in
            [(a, b, c) for a in (False, True) for b in (False, True) for c in (False, True)]}
_STAMP = struct.Struct("<iI")
_MAX_NS = 2**31 * NS


def encode_joint_state(t_ns: int, position: FloatArray | None = None, velocity: FloatArray | None = None,
                       effort: FloatArray | None = None) -> bytes:
    """CDR bytes of the JointState :func:`delta_description.ros.convert.joint_state_msg` builds
    (stamp ``t_ns`` >= 0, the three shoulders' names, omitted fields empty). Values are not
    checked (the caller's own state): shapes must be (3,)."""
    if not 0 <= t_ns < _MAX_NS:
        raise InputError(f"time must be in [0, {_MAX_NS}) ns (builtin_interfaces/Time), got {t_ns}")
    fields = (position, velocity, effort)
    present = (position is not None, velocity is not None, effort is not None)
    args: list[float | int] = []
    for f in fields:
        if f is None:
            args.append(0)
        else:
            a, b, c = f
            args += (3, float(a), float(b), float(c))
    return b"".join((_ENCAPSULATION, _STAMP.pack(t_ns // NS, t_ns % NS), _BLOCK, _LAYOUTS[present].pack(*args)))


def decode_joint_state(data: bytes, *, need: str = "pve") -> tuple[int, FloatArray, FloatArray, FloatArray]:
    """``(t_ns, position, velocity, effort)`` of JointState CDR bytes, exactly as
    :func:`delta_description.ros.convert.joint_state_arrays` returns them for the deserialized
    message (absent optional fields NaN; ``need`` lists the required ones).

    Raises:
        InputError: what ``joint_state_arrays`` refuses, and bytes that are not a JointState.
    """
    if data[:4] == _ENCAPSULATION and data[12:12 + len(_BLOCK)] == _BLOCK:
        sec, nsec = _STAMP.unpack_from(data, 4)
        off = 4 + _SEQ0
        counts = []
        for _ in range(3):  # the lengths decide the layout: read them one by one
            if len(data) < off + 4:
                break
            (c,) = struct.unpack_from("<I", data, off)
            if c not in (0, 3):
                break
            counts.append(c)
            off += 4
            if c:
                off += -(off - 4) % 8 + 24
        else:
            if len(data) >= off and sec >= 0:
                present = (counts[0] == 3, counts[1] == 3, counts[2] == 3)
                vals = _LAYOUTS[present].unpack_from(data, 4 + _SEQ0)
                out: list[FloatArray] = []
                i = 0
                for key, has, unit in (("p", present[0], "position"), ("v", present[1], "velocity"),
                                       ("e", present[2], "effort")):
                    i += 1  # the length
                    if not has:
                        if key in need:
                            raise InputError(f"JointState {unit} is empty but required")
                        out.append(np.full(3, math.nan))
                        continue
                    arr = np.array(vals[i:i + 3], dtype=np.float64)
                    i += 3
                    if not (math.isfinite(arr[0]) and math.isfinite(arr[1]) and math.isfinite(arr[2])):
                        raise InputError(f"JointState {unit} must be finite, got {arr.tolist()!r}")
                    out.append(arr)
                return sec * NS + nsec, out[0], out[1], out[2]
    return _decode_slow(data, need)


def _decode_slow(data: bytes, need: str) -> tuple[int, FloatArray, FloatArray, FloatArray]:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    try:
        msg = deserialize_message(data, JointState)
    except Exception as exc:  # rclpy raises a bare RuntimeError-like error for garbage
        raise InputError(f"not a sensor_msgs/JointState ({len(data)} bytes): {exc}") from None
    return joint_state_arrays(msg, need=need)


__all__ = ["decode_joint_state", "encode_joint_state"]
