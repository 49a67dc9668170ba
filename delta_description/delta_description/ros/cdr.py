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
from typing import Any

import numpy as np

from delta_description.errors import InputError
from delta_description.robot import JOINT_NAMES
from delta_description.ros.convert import FloatArray, joint_state_arrays
from delta_description.ros.interfaces import BASE_FRAME, EE_JOINT_NAME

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


def _stamp(t_ns: int) -> bytes:
    """The CDR header and ``builtin_interfaces/Time`` of ``t_ns`` (refused outside its int32 seconds)."""
    if not 0 <= t_ns < _MAX_NS:
        raise InputError(f"time must be in [0, {_MAX_NS}) ns (builtin_interfaces/Time), got {t_ns}")
    return _ENCAPSULATION + _STAMP.pack(t_ns // NS, t_ns % NS)


def encode_joint_state(t_ns: int, position: FloatArray | None = None, velocity: FloatArray | None = None,
                       effort: FloatArray | None = None) -> bytes:
    """CDR bytes of the JointState :func:`delta_description.ros.convert.joint_state_msg` builds
    (stamp ``t_ns`` >= 0, the three shoulders' names, omitted fields empty). Values are not
    checked (the caller's own state): shapes must be (3,)."""
    fields = (position, velocity, effort)
    present = (position is not None, velocity is not None, effort is not None)
    args: list[float | int] = []
    for f in fields:
        if f is None:
            args.append(0)
        else:
            a, b, c = f
            args += (3, float(a), float(b), float(c))
    return b"".join((_stamp(t_ns), _BLOCK, _LAYOUTS[present].pack(*args)))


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


def _deserialize(data: bytes, cls: Any) -> Any:
    """rclpy's deserializer, its failure as an InputError naming the type (the general path)."""
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(data, cls)
    except Exception as exc:  # rclpy raises a bare RuntimeError-like error for garbage
        name = f"{cls.__module__.split('.')[0]}/{cls.__name__}"
        raise InputError(f"not a {name} ({len(data)} bytes): {exc}") from None


def _decode_slow(data: bytes, need: str) -> tuple[int, FloatArray, FloatArray, FloatArray]:
    from sensor_msgs.msg import JointState

    return joint_state_arrays(_deserialize(data, JointState), need=need)


# ----- set-point chunks: JointTrajectory and MultiDOFJointTrajectory -------------------------------
# A chunk carries 50-100 points; as message objects one costs 3-9 ms to build and as much to read
# back (every point, vector and duration a Python object), on the 2-core machine's second core
# next to the plant and the controller. As bytes it is one struct pack / unpack.


def _points_format(n: int, start: int, point: tuple[tuple[str, int], ...]) -> str:
    """A struct format for ``n`` points from data offset ``start``; ``point`` lists the fields of
    one point: ("I", k) k 4-byte words (a sequence length, a duration's sec/nanosec), ("d", k) k
    doubles (8-aligned when k > 0)."""
    fmt, off = ["<"], start
    for _ in range(n):
        for kind, k in point:
            if kind == "d":
                if not k:
                    continue
                pad = -off % 8
                fmt.append("x" * pad + f"{k}d")
                off += pad + 8 * k
            else:  # "I": k uint32 / int32 words (4-aligned by construction)
                pad = -off % 4
                fmt.append("x" * pad + "i" * k)
                off += pad + 4 * k
    return "".join(fmt)


class _ChunkCodec:
    """One chunk type's layout: a constant block (frame id, names) after the stamp, then the points."""

    def __init__(self, block: bytes, point: tuple[tuple[str, int], ...]) -> None:
        self.block = block
        self.start = 8 + len(block)  # data offset of the points' count
        self.point = point
        self._structs: dict[int, struct.Struct] = {}

    def struct(self, n: int) -> struct.Struct:
        s = self._structs.get(n)
        if s is None:
            s = self._structs[n] = struct.Struct(_points_format(n, self.start + 4, self.point))
        return s

    def encode(self, t_ns: int, rows: list[float | int], n: int) -> bytes:
        return b"".join((_stamp(t_ns), self.block, struct.pack("<I", n),
                         self.struct(n).pack(*rows)))

    def values(self, data: bytes, width: int) -> tuple[int, np.ndarray] | None:
        """``(t_ns, (n, width) array of every value)`` for bytes in this layout, else None."""
        if data[:4] != _ENCAPSULATION or data[12:12 + len(self.block)] != self.block:
            return None
        off = 4 + self.start
        if len(data) < off + 4:
            return None
        (n,) = struct.unpack_from("<I", data, off)
        if n == 0 or n > 100_000:
            return None
        s = self.struct(n)
        if len(data) < off + 4 + s.size:
            return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        if sec < 0:
            return None
        return sec * NS + nsec, np.array(s.unpack_from(data, off + 4), dtype=np.float64).reshape(n, width)


def _block(frame_id: str, names: tuple[str, ...]) -> bytes:
    out, offset = _string(frame_id, 8)
    out += struct.pack("<I", len(names))
    offset += 4
    for n in names:
        raw, offset = _string(n, offset)
        out += raw
    return out


# JointTrajectoryPoint: positions, velocities, accelerations (3 each), effort (empty), time_from_start
_JOINT = _ChunkCodec(_block("", tuple(JOINT_NAMES)),
                     (("I", 1), ("d", 3), ("I", 1), ("d", 3), ("I", 1), ("d", 3), ("I", 1), ("I", 2)))
_JOINT_WIDTH = 15
# MultiDOFJointTrajectoryPoint: one Transform (translation, rotation x y z w), one Twist velocity, one
# Twist acceleration (linear, angular), time_from_start
_CART = _ChunkCodec(_block(BASE_FRAME, (EE_JOINT_NAME,)),
                    (("I", 1), ("d", 7), ("I", 1), ("d", 6), ("I", 1), ("d", 6), ("I", 2)))
_CART_WIDTH = 24


def _chunk_arrays(what: str, offsets_ns: np.ndarray | None, *arrays: np.ndarray
                  ) -> tuple[list[list[list[float]]], list[int]]:
    rows = [np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in arrays]
    n = rows[0].shape[0]
    if any(r.ndim != 2 or r.shape != (n, 3) for r in rows) or n == 0:
        raise InputError(f"{what} arrays must all be (N, 3) with N >= 1, got {[r.shape for r in rows]}")
    if offsets_ns is None:
        return [r.tolist() for r in rows], []
    off = np.atleast_1d(np.asarray(offsets_ns, dtype=np.int64))
    if off.shape != (n,) or (off < 0).any():
        raise InputError(f"{what} offsets_ns must be ({n},) and >= 0 ns, got {off.tolist()!r}")
    return [r.tolist() for r in rows], off.tolist()


def encode_joint_setpoint(t_ns: int, offsets_ns: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                          acceleration: np.ndarray) -> bytes:
    """CDR bytes of :func:`delta_description.ros.convert.joint_setpoint_msg` (same arguments)."""
    (q, qd, qdd), off = _chunk_arrays("joint set-point", offsets_ns, position, velocity, acceleration)
    flat: list[float | int] = []
    for a, b, c, o in zip(q, qd, qdd, off, strict=True):
        flat += (3, *a, 3, *b, 3, *c, 0, o // NS, o % NS)
    return _JOINT.encode(int(t_ns), flat, len(q))


def encode_cartesian_setpoint(t_ns: int, dt_ns: int, position: np.ndarray, velocity: np.ndarray,
                              acceleration: np.ndarray) -> bytes:
    """CDR bytes of :func:`delta_description.ros.convert.cartesian_setpoint_msg` (same arguments)."""
    (p, v, a), _ = _chunk_arrays("Cartesian set-point", None, position, velocity, acceleration)
    flat: list[float | int] = []
    for j, (x, y, z) in enumerate(zip(p, v, a, strict=True)):
        o = j * dt_ns
        flat += (1, *x, 0.0, 0.0, 0.0, 1.0, 1, *y, 0.0, 0.0, 0.0, 1, *z, 0.0, 0.0, 0.0, o // NS, o % NS)
    return _CART.encode(int(t_ns), flat, len(p))


def _offsets(v: np.ndarray) -> np.ndarray:
    return v[:, -2].astype(np.int64) * NS + v[:, -1].astype(np.int64)


def decode_joint_setpoint(data: bytes) -> tuple[int, np.ndarray, FloatArray, FloatArray, FloatArray]:
    """:func:`delta_description.ros.convert.joint_setpoint_arrays` of JointTrajectory CDR bytes: the
    same results, and the same errors (anything but this suite's own layout, and anything the fast
    path would refuse, goes through rclpy's deserializer and that function)."""
    got = _JOINT.values(data, _JOINT_WIDTH)
    if got is not None:
        t_ns, v = got
        if (v[:, 0] == 3).all() and (v[:, 4] == 3).all() and (v[:, 8] == 3).all() and (v[:, 12] == 0).all():
            q, qd, qdd = v[:, 1:4].copy(), v[:, 5:8].copy(), v[:, 9:12].copy()
            if np.isfinite(v[:, :12]).all():
                return t_ns, _offsets(v), q, qd, qdd
    from trajectory_msgs.msg import JointTrajectory

    from delta_description.ros.convert import joint_setpoint_arrays

    return joint_setpoint_arrays(_deserialize(data, JointTrajectory))


def decode_cartesian_setpoint(data: bytes) -> tuple[int, np.ndarray, FloatArray, FloatArray, FloatArray]:
    """:func:`delta_description.ros.convert.cartesian_setpoint_arrays` of MultiDOFJointTrajectory CDR
    bytes (the same results and errors, as :func:`decode_joint_setpoint`)."""
    got = _CART.values(data, _CART_WIDTH)
    if got is not None:
        t_ns, v = got
        if (v[:, 0] == 1).all() and (v[:, 8] == 1).all() and (v[:, 15] == 1).all():
            p, vel, acc = v[:, 1:4].copy(), v[:, 9:12].copy(), v[:, 16:19].copy()
            if np.isfinite(v[:, :22]).all():
                return t_ns, _offsets(v), p, vel, acc
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from delta_description.ros.convert import cartesian_setpoint_arrays

    return cartesian_setpoint_arrays(_deserialize(data, MultiDOFJointTrajectory))


# ----- geometry_msgs/PointStamped (the plant's /delta/ee_position, every tick) --------------------------
_POINT_BLOCKS: dict[str, tuple[bytes, struct.Struct]] = {}


def encode_point_stamped(t_ns: int, point: FloatArray, frame_id: str) -> bytes:
    """CDR bytes of :func:`delta_description.ros.convert.point_stamped_msg` (same arguments)."""
    cached = _POINT_BLOCKS.get(frame_id)
    if cached is None:
        block, off = _string(frame_id, 8)
        cached = _POINT_BLOCKS[frame_id] = (block, struct.Struct("<" + "x" * (-off % 8) + "3d"))
    block, xyz = cached
    x, y, z = point
    return b"".join((_stamp(t_ns), block, xyz.pack(x, y, z)))


__all__ = ["decode_cartesian_setpoint", "decode_joint_setpoint", "decode_joint_state", "encode_cartesian_setpoint",
           "encode_joint_setpoint", "encode_joint_state", "encode_point_stamped"]
