"""The live scene's protobuf bytes from templates: what :mod:`.scene` builds, without building it.

The 30 Hz scene and transforms cost the live view most of its CPU when every frame builds ~200
``foxglove.messages`` objects and encodes them (~0.55 ms a frame, ``docs/benchmarks.md``, view).
Only numbers change from one frame to the next, so :class:`SceneWire` has the SDK encode each
message once, for one robot, with a distinct sentinel in every number that moves (positions,
orientations, rod lengths), finds where each sentinel's 8 bytes landed, and from then on writes
the frame's numbers over them (one numpy scatter) and prefixes the frame's timestamp.

Why this is exact: protobuf's wire format is a sequence of ``(field, value)`` records, a
``double`` always 8 little-endian bytes, so overwriting one changes nothing else. The bytes equal
``scene_update(...).encode()`` (and ``frame_transforms``, ``trails_update``) except that a moving
number that is exactly ``0.0`` is written as an explicit zero where the SDK leaves it out (the same
value to every decoder), and a trail's points come after its colour (a repeated field; protobuf
decoders take fields in any order). ``tests/delta_bringup_scripts/test_view_scene.py`` decodes both
and compares them record by record.

Layout used (the foxglove protobuf schemas; checked against the SDK's own encoding at start-up):
``SceneUpdate`` = deletions (field 1) and entities (field 2); ``SceneEntity``, ``SceneEntityDeletion``
and ``FrameTransform`` have their ``timestamp`` as field 1; ``FrameTransforms`` = transforms (field 1);
``SceneEntity.lines`` is field 11 and ``LinePrimitive.points`` field 5 of ``Point3`` (x, y, z = 1, 2, 3).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from foxglove import Channel, Schema
from foxglove.messages import (
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Quaternion,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    Timestamp,
    Vector3,
)
from numpy.typing import NDArray

from delta_bringup_scripts.view import scene as sc
from delta_bringup_scripts.view.figure import FloatArray, joint_transforms, robot_figure, urdf_joint_values
from delta_description import Robot
from delta_description.errors import InputError

#: First sentinel: far outside any robot's numbers (m, rad), each next one 1/1024 larger (exact in binary).
_SENTINEL0 = 7.25e5
_SENTINEL_STEP = 2.0 ** -10


def varint(n: int) -> bytes:
    """Protobuf base-128 varint of ``n >= 0``."""
    out = bytearray()
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def timestamp_field(stamp_ns: int) -> bytes:
    """Field 1 (``timestamp``) of an entity, deletion or transform: a ``foxglove.Timestamp`` as the SDK
    writes it (``sec`` = 1, ``nsec`` = 2, zeros left out, the field itself always present)."""
    if stamp_ns < 0:
        raise InputError(f"a scene stamp must be >= 0 ns, got {stamp_ns}")
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    body = (b"\x08" + varint(sec) if sec else b"") + (b"\x10" + varint(nsec) if nsec else b"")
    return b"\x0a" + varint(len(body)) + body


def _records(message: bytes) -> list[tuple[int, int, int]]:
    """``(field, start, end)`` of each top-level record of a protobuf message (wire types 0, 1, 2, 5)."""
    out, i = [], 0
    while i < len(message):
        start = i
        key, i = _read_varint(message, i)
        kind = key & 7
        if kind == 0:
            _, i = _read_varint(message, i)
        elif kind == 1:
            i += 8
        elif kind == 2:
            n, i = _read_varint(message, i)
            i += n
        elif kind == 5:
            i += 4
        else:
            raise ValueError(f"unsupported protobuf wire type {kind} at byte {start}")
        out.append((key >> 3, start, i))
    if i != len(message):
        raise ValueError("truncated protobuf message")
    return out


def _read_varint(b: bytes, i: int) -> tuple[int, int]:
    n = shift = 0
    while True:
        byte = b[i]
        i += 1
        n |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return n, i


def _unstamped(message: bytes, field: int) -> list[tuple[bytes, bytes]]:
    """Each record of ``field`` in ``message`` as (its key byte, its body without field 1 -- the timestamp)."""
    out = []
    for f, start, end in _records(message):
        if f != field:
            raise ValueError(f"unexpected field {f} in a template (expected only field {field})")
        key = message[start:start + 1]
        _, body_start = _read_varint(message, start + 1)
        body = message[body_start:end]
        out.append((key, b"".join(body[s:e] for g, s, e in _records(body) if g != 1)))
    return out


class _Template:
    """Records of one repeated field (entities, deletions, transforms) whose bodies are the SDK's encoding
    with the timestamp taken out and the moving numbers at known offsets. Per length of the timestamp
    field (it changes only when a varint of the stamp grows), the whole message is laid out once: a
    frame is then one scatter of the numbers and the stamp into a copy of it."""

    def __init__(self, message: bytes, field: int, n_values: int) -> None:
        self.records = _unstamped(message, field)
        joined = b"".join(b for _, b in self.records)
        offsets = []
        for k in range(n_values):
            pattern = struct.pack("<d", _SENTINEL0 + k * _SENTINEL_STEP)
            at = joined.find(pattern)
            if at < 0 or joined.find(pattern, at + 1) >= 0:
                raise RuntimeError(f"scene template: moving number {k} found {'no' if at < 0 else 'more than one'} "
                                   "time(s) in the SDK's encoding; the foxglove schema changed")
            offsets.append(at)
        self.offsets = np.asarray(offsets)
        self._layouts: dict[int, tuple[NDArray[np.uint8], NDArray[np.intp], NDArray[np.intp]]] = {}

    def _layout(self, stamp_len: int) -> tuple[NDArray[np.uint8], NDArray[np.intp], NDArray[np.intp]]:
        """(message bytes, index of every value byte, index of every stamp byte) for stamps of this length."""
        if stamp_len not in self._layouts:
            parts, stamp_at, shift = [], [], []  # shift: where each record's body starts, minus its start in joined
            pos = joined_pos = 0
            for key, body in self.records:
                head = key + varint(stamp_len + len(body))
                parts += [head, bytes(stamp_len), body]
                stamp_at.append(pos + len(head))
                body_at = pos + len(head) + stamp_len
                shift.append((joined_pos, joined_pos + len(body), body_at - joined_pos))
                pos = body_at + len(body)
                joined_pos += len(body)
            moved = np.empty_like(self.offsets)
            for a, b, d in shift:
                inside = (self.offsets >= a) & (self.offsets < b)
                moved[inside] = self.offsets[inside] + d
            self._layouts[stamp_len] = (np.frombuffer(b"".join(parts), dtype=np.uint8).copy(),
                                        moved[:, None] + np.arange(8)[None, :],
                                        np.asarray(stamp_at)[:, None] + np.arange(stamp_len)[None, :])
        return self._layouts[stamp_len]

    def encode(self, values: FloatArray, stamp: bytes) -> bytes:
        buffer, value_index, stamp_index = self._layout(len(stamp))
        buffer[value_index] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(-1, 8)
        buffer[stamp_index] = np.frombuffer(stamp, dtype=np.uint8)
        return buffer.tobytes()


def _sentinels(n: int) -> FloatArray:
    out: FloatArray = _SENTINEL0 + np.arange(n, dtype=np.float64) * _SENTINEL_STEP
    return out


def _stamped(records: list[tuple[bytes, bytes]], stamp: bytes) -> bytes:
    return b"".join(k + varint(len(stamp) + len(body)) + stamp + body for k, body in records)


class SceneWire:
    """Encoded scene messages of one robot, frame after frame (one object per live view or bag).

    Args:
        robot: the robot drawn.
        workspace: draw the workspace boundary in :meth:`scene` (as ``scene_update(workspace=...)``).
        frame_id: the frame everything is in.
    """

    def __init__(self, robot: Robot, workspace: bool = False, frame_id: str = sc.BASE_FRAME) -> None:
        self.robot, self.frame_id, self.workspace = robot, frame_id, workspace
        fig = robot_figure(robot, np.zeros(3))
        n_robot = sc.robot_values(robot, fig).size
        unstamped = Timestamp(sec=0, nsec=0)
        self._robot = _Template(SceneUpdate(entities=sc.entities_from_values(
            robot, _sentinels(n_robot), unstamped, frame_id)).encode(), 2, n_robot)
        self._optional: dict[tuple[Any, ...], list[tuple[bytes, bytes]]] = {}
        self._joints = [(parent, child) for parent, child, _, _ in joint_transforms(robot, {})]
        n_tf = 7 * len(self._joints)
        s = _sentinels(n_tf).reshape(-1, 7)
        self._tf = _Template(FrameTransforms(transforms=[
            FrameTransform(timestamp=unstamped, parent_frame_id=p, child_frame_id=c,
                           translation=Vector3(x=v[0], y=v[1], z=v[2]),
                           rotation=Quaternion(x=v[3], y=v[4], z=v[5], w=v[6]))
            for (p, c), v in zip(self._joints, s, strict=True)]).encode(), 1, n_tf)
        self._lines: dict[str, bytes] = {}

    def _cached(self, key: tuple[Any, ...], message: Callable[[], SceneUpdate], field: int
                ) -> list[tuple[bytes, bytes]]:
        """The unstamped records of ``field`` of ``message()``, encoded once per ``key``."""
        if key not in self._optional:
            if len(self._optional) > 64:
                self._optional.clear()
            self._optional[key] = _unstamped(message().encode(), field)
        return self._optional[key]

    def scene(self, theta: Any, stamp_ns: int, goal: Any = None) -> bytes:
        """``scene_update(robot, theta, stamp_ns=stamp_ns, goal=goal, workspace=...).encode()`` (no trails).

        Raises:
            InputError: bad joint angles or goal, a negative stamp. UnreachableError: no forward solution.
        """
        stamp = timestamp_field(stamp_ns)
        fig = robot_figure(self.robot, theta)
        present: set[str] = set()
        extra: list[tuple[bytes, bytes]] = []
        if goal is not None:
            g = np.asarray(goal, dtype=np.float64)
            if g.shape != (3,) or not np.isfinite(g).all():
                raise InputError(f"goal must be 3 finite numbers (m), got {g.tolist()}")
            extra += self._cached(("goal", *g.tolist()), lambda: SceneUpdate(entities=[
                sc.goal_entity(g, Timestamp(sec=0, nsec=0), self.frame_id)]), 2)
            present.add("goal")
        if self.workspace:
            ws = self._cached(("workspace",), lambda: SceneUpdate(entities=[e for e in (
                sc.workspace_entity(self.robot, Timestamp(sec=0, nsec=0), self.frame_id),) if e is not None]), 2)
            if ws:
                extra += ws
                present.add("workspace")
        gone = tuple(eid for eid in sc.OPTIONAL_IDS if eid not in present)
        deletions = self._deletions(gone)
        return (_stamped(deletions, stamp) + self._robot.encode(sc.robot_values(self.robot, fig), stamp)
                + _stamped(extra, stamp))

    def _deletions(self, ids: tuple[str, ...]) -> list[tuple[bytes, bytes]]:
        return self._cached(("deleted", *ids), lambda: SceneUpdate(deletions=[
            SceneEntityDeletion(timestamp=Timestamp(sec=0, nsec=0), type=SceneEntityDeletionType.MatchingId, id=eid)
            for eid in ids]), 1)

    def transforms(self, theta: Any, stamp_ns: int) -> bytes:
        """``frame_transforms(robot, theta, stamp_ns=stamp_ns).encode()``."""
        stamp = timestamp_field(stamp_ns)
        moved = joint_transforms(self.robot, urdf_joint_values(robot_figure(self.robot, theta)))
        values = np.array([(*t, *q) for _, _, t, q in moved], dtype=np.float64).ravel()
        return self._tf.encode(values, stamp)

    def _line_head(self, eid: str, rgba: tuple[float, float, float, float]) -> bytes:
        if eid not in self._lines:
            line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=sc.TRAIL_WIDTH,
                                 scale_invariant=False, points=[], color=sc.color(rgba))
            self._lines[eid] = line.encode()
        return self._lines[eid]

    def trails(self, stamp_ns: int, desired_trail: Any = None, measured_trail: Any = None) -> bytes:
        """``trails_update(stamp_ns=..., desired_trail=..., measured_trail=...).encode()``."""
        stamp = timestamp_field(stamp_ns)
        frame = self.frame_id.encode()
        frame_field = b"\x12" + varint(len(frame)) + frame  # SceneEntity.frame_id: field 2
        entities: list[bytes] = []
        gone: list[str] = []
        for eid, trail, rgba in (("desired_trail", desired_trail, sc.DESIRED_RGBA),
                                 ("measured_trail", measured_trail, sc.MEASURED_RGBA)):
            pts = None if trail is None else sc.trail_points(trail, eid)
            if pts is None or pts.shape[0] < 2:
                gone.append(eid)
                continue
            line = self._line_head(eid, rgba) + point3_records(pts, field=5)
            body = (stamp + frame_field + b"\x1a" + varint(len(eid)) + eid.encode()  # id: field 3
                    + b"\x5a" + varint(len(line)) + line)  # lines: field 11
            entities.append(b"\x12" + varint(len(body)) + body)
        return _stamped(self._deletions(tuple(gone)), stamp) + b"".join(entities)


def protobuf_channel(topic: str, message_type: Any, context: Any) -> Channel:
    """A raw channel for the bytes of ``message_type`` (a ``foxglove.messages`` class: ``SceneUpdate``,
    ``FrameTransforms``) with the schema its typed channel would advertise."""
    schema = message_type.get_schema()
    return Channel(topic, message_encoding="protobuf", schema=Schema(name=schema.name, encoding=schema.encoding,
                                                                     data=schema.data), context=context)


def point3_records(points: FloatArray, field: int) -> bytes:
    """``points`` ``(N, 3)`` as N records of ``field``, each a ``foxglove.Point3`` with x, y, z written
    explicitly (27 bytes: three keys and three doubles), in one numpy pass."""
    p = np.ascontiguousarray(points, dtype="<f8")
    n = p.shape[0]
    out = np.empty((n, 29), dtype=np.uint8)
    out[:, 0] = (field << 3) | 2
    out[:, 1] = 27
    for j, key in enumerate((0x09, 0x11, 0x19)):
        out[:, 2 + 9 * j] = key
        out[:, 3 + 9 * j:11 + 9 * j] = p[:, j:j + 1].view(np.uint8).reshape(n, 8)
    return out.tobytes()


__all__ = ["SceneWire", "point3_records", "protobuf_channel", "timestamp_field", "varint"]
