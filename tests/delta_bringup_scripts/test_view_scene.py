"""The drawn robot (view.figure) and its Foxglove scene (view.scene): geometry checked against the
kinematics; the loop closures hold to arithmetic precision (1e-9 m), nothing looser is physical."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest

from delta_bringup_scripts.view.figure import (
    SIDES,
    joint_transforms,
    quat_mul,
    robot_figure,
    urdf_joint_values,
    workspace_outline,
)
from delta_bringup_scripts.view.scene import frame_transforms, scene_update, trails_update
from delta_bringup_scripts.view.scene_wire import SceneWire
from delta_description import Robot
from delta_description.errors import InputError, UnreachableError
from delta_kinematics import DeltaKinematics
from delta_kinematics.workspace import workspace_mask

TOL_M = 1e-9


def _poses(robot: Robot, rng: np.random.Generator, n: int = 30) -> np.ndarray:
    kin = DeltaKinematics.from_robot(robot)
    lim = robot.limits
    theta = rng.uniform(lim.joint_min_rad + 0.2, lim.joint_max_rad - 0.2, size=(n, 3))
    ok = np.isfinite(kin.forward(theta, strict=False)).all(axis=1)
    assert ok.sum() >= n // 2
    out: np.ndarray = theta[ok]
    return out


def test_figure_links_have_their_lengths_and_rods_close_the_loops(robot: Robot, rng: np.random.Generator) -> None:
    g = robot.geometry
    kin = DeltaKinematics.from_robot(robot)
    phi = np.arange(3) * 2 * np.pi / 3
    axis_y = np.stack((-np.sin(phi), np.cos(phi), np.zeros(3)), axis=1)
    for th in _poses(robot, rng):
        fig = robot_figure(robot, th)
        np.testing.assert_allclose(fig.tool, kin.forward(th), atol=TOL_M)
        np.testing.assert_allclose(np.linalg.norm(fig.elbows - fig.shoulders, axis=1), g.upper_arm_length, atol=TOL_M)
        for j, (_, sign) in enumerate(SIDES):
            rod = fig.rods[:, j]
            np.testing.assert_allclose(np.linalg.norm(rod[:, 1] - rod[:, 0], axis=1), g.forearm_length, atol=TOL_M)
            # the rod driven by the passive angles ends at its platform attachment: the loop closes
            np.testing.assert_allclose(rod[:, 1], fig.platform_joints + sign * g.forearm_rod_spacing / 2 * axis_y,
                                       atol=TOL_M)


def _compose(robot: Robot, th: np.ndarray) -> dict[str, np.ndarray]:
    """Position of every URDF link in base_link, chaining the joint transforms."""
    fig = robot_figure(robot, th)
    pose: dict[str, tuple[np.ndarray, np.ndarray]] = {"base_link": (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))}
    for parent, child, t, q in joint_transforms(robot, urdf_joint_values(fig)):
        pt, pq = pose[parent]
        v = np.array([*t, 0.0])
        conj = pq * np.array([-1, -1, -1, 1])
        pose[child] = (pt + quat_mul(quat_mul(pq, v), conj)[:3], quat_mul(pq, np.array(q)))
    return {k: v[0] for k, v in pose.items()}


def test_urdf_transforms_put_every_link_where_the_figure_is(robot: Robot, rng: np.random.Generator) -> None:
    for th in _poses(robot, rng, 10):
        fig = robot_figure(robot, th)
        at = _compose(robot, th)
        np.testing.assert_allclose(at["tool"], fig.tool, atol=TOL_M)
        np.testing.assert_allclose(at["platform"], fig.platform, atol=TOL_M)
        for i in range(3):
            np.testing.assert_allclose(at[f"upper_arm_{i + 1}"], fig.shoulders[i], atol=TOL_M)
            for j, (side, _) in enumerate(SIDES):
                np.testing.assert_allclose(at[f"forearm_{i + 1}_{side}_end"], fig.rods[i, j, 1], atol=TOL_M)
                np.testing.assert_allclose(at[f"platform_joint_{i + 1}_{side}"], fig.rods[i, j, 1], atol=TOL_M)


def test_workspace_outline_is_the_boundary(thesis_robot: Robot) -> None:
    kin = DeltaKinematics.from_robot(thesis_robot)
    loops = workspace_outline(thesis_robot)
    assert len(loops) >= 3
    for loop in loops:
        r = np.linalg.norm(loop[:, :2], axis=1, keepdims=True)
        radial = np.concatenate((loop[:, :2] / r, np.zeros((len(loop), 1))), axis=1)
        assert workspace_mask(kin, loop).all()  # on the inside of the bisection
        assert not workspace_mask(kin, loop + 2e-4 * radial).any()  # 0.2 mm out: outside (bisection to 0.1 mm)


def test_scene_refuses_bad_input_and_encodes(thesis_robot: Robot) -> None:
    th = np.array([0.5, 0.5, 0.5])
    with pytest.raises(InputError, match="not finite"):
        scene_update(thesis_robot, [np.nan, 0.5, 0.5])
    with pytest.raises(InputError, match="3 numbers"):
        scene_update(thesis_robot, [0.5, 0.5])
    with pytest.raises(InputError, match="goal"):
        scene_update(thesis_robot, th, goal=[0.0, np.inf, -0.7])
    with pytest.raises(InputError, match=">= 0 ns"):
        scene_update(thesis_robot, th, stamp_ns=-1)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        scene_update(thesis_robot, th, desired_trail=[1.0, 2.0, 3.0])
    with pytest.raises(UnreachableError):
        frame_transforms(thesis_robot, [3.0, 0.0, 0.0])  # the spheres miss by 0.61 m
    trail = np.stack((np.linspace(0.01, 0.1, 50), np.full(50, 0.02), np.full(50, -0.7)), axis=1)  # proto3 omits zeros
    bare = scene_update(thesis_robot, th, stamp_ns=5).encode()
    full = scene_update(thesis_robot, th, stamp_ns=5, desired_trail=trail, measured_trail=trail,
                        goal=[0.0, 0.0, -0.7], workspace=True).encode()
    # every trail point is 3 doubles on the wire (protobuf: 3 x 9 bytes + framing)
    assert len(full) - len(bare) > 2 * 50 * 27
    assert len(trails_update(desired_trail=trail).encode()) > 50 * 27
    assert len(frame_transforms(thesis_robot, th, stamp_ns=5).encode()) > 0


def _decode(message: bytes) -> list[tuple[int, Any]]:
    """A protobuf message as ``(field, value)`` records, nested messages decoded where the bytes parse as
    one, numbers that are zero left out (proto3: an explicit zero and an absent field are the same value),
    records sorted by field (stable: a repeated field keeps its order). Written here from the wire format
    spec, independently of :mod:`~delta_bringup_scripts.view.scene_wire`."""
    def varint(i: int) -> tuple[int, int]:
        n = shift = 0
        while True:
            b = message[i]
            n, shift, i = n | (b & 0x7F) << shift, shift + 7, i + 1
            if not b & 0x80:
                return n, i

    out: list[tuple[int, Any]] = []
    i = 0
    while i < len(message):
        key, i = varint(i)
        if key & 7 == 0:
            v, i = varint(i)
            if v:
                out.append((key >> 3, v))
        elif key & 7 == 1:
            (d,) = struct.unpack_from("<d", message, i)
            i += 8
            if d != 0.0:
                out.append((key >> 3, d))
        elif key & 7 == 5:
            (f,) = struct.unpack_from("<f", message, i)
            i += 4
            if f != 0.0:
                out.append((key >> 3, f))
        elif key & 7 == 2:
            n, i = varint(i)
            body = message[i:i + n]
            i += n
            try:
                out.append((key >> 3, _decode(body)))
            except (IndexError, ValueError, struct.error):
                out.append((key >> 3, body))
        else:
            raise ValueError(f"wire type {key & 7}")
    if i != len(message):
        raise ValueError("overrun")
    return sorted(out, key=lambda r: r[0])


def test_template_bytes_decode_as_the_sdks_messages(robot: Robot, rng: np.random.Generator) -> None:
    """The live view's scene, transforms and trails (:class:`SceneWire`) carry every number of the SDK's
    own encoding of the same messages, exactly (bit for bit: the bytes are copied, not computed again)."""
    wire, wire_ws = SceneWire(robot), SceneWire(robot, workspace=True)
    stamps = [0, 5, 999_999_999, 1_000_000_000, 1_765_800_000_123_456_789]  # every varint length of sec / nsec
    for k, th in enumerate(_poses(robot, rng, 12)):
        stamp = stamps[k % len(stamps)]
        goal = None if k % 3 == 0 else [0.01 * k, -0.02, -0.7]
        assert _decode(wire.scene(th, stamp, goal)) == _decode(scene_update(robot, th, stamp_ns=stamp, goal=goal)
                                                                 .encode())
        assert _decode(wire_ws.scene(th, stamp, goal)) == _decode(
            scene_update(robot, th, stamp_ns=stamp, goal=goal, workspace=True).encode())
        assert _decode(wire.transforms(th, stamp)) == _decode(frame_transforms(robot, th, stamp_ns=stamp).encode())
        trail = rng.normal(0.0, 0.1, size=(int(rng.integers(0, 40)), 3))
        if len(trail) > 3:
            trail[2, 0] = 0.0  # an exact zero: explicit on one side, left out on the other
            trail[3] = np.nan  # skipped by both
        measured = None if k % 2 else trail[::-1]
        assert _decode(wire.trails(stamp, trail, measured)) == _decode(
            trails_update(stamp_ns=stamp, desired_trail=trail, measured_trail=measured).encode())
    with pytest.raises(InputError, match=">= 0 ns"):
        wire.scene(np.zeros(3), -1)
    with pytest.raises(InputError, match="goal"):
        wire.scene(np.zeros(3), 0, goal=[0.0, np.nan, -0.7])
    with pytest.raises(InputError, match="not finite"):
        wire.transforms([np.nan, 0.0, 0.0], 0)


def test_shipped_foxglove_layout_is_current() -> None:
    """The layout file in the repository is what view.layout builds (regenerate: python -m
    delta_bringup_scripts.view.layout) and names the view's channels."""
    from delta_bringup_scripts.view.layout import LAYOUT_FILE, layout_json

    text = LAYOUT_FILE.read_text(encoding="utf-8")
    assert text == layout_json()
    for topic in ("/delta/scene", "/delta/scene_trails", "/robot_description", "/delta/target", "/delta/view/circle",
                  "/delta/joint_states.effort[0]", "/diagnostics"):
        assert topic in text


def test_layout_shows_a_bags_robot_markers_in_the_3d_panel() -> None:
    """A bag's robot (MarkerArray, bag/scene.py) is visible in the 3-D panel next to the live scene;
    watched_topics (what delta bench view's client subscribes) is what the panels name."""
    import json

    from delta_bringup_scripts.bag.scene import ROBOT_MARKERS, ROBOT_TRAILS
    from delta_bringup_scripts.view.layout import build_layout, watched_topics

    layout = json.loads(build_layout().to_json())

    def configs_3d(node: object) -> list[Any]:  # the 3-D panels' configs (the dicts with a followTf)
        if isinstance(node, dict):
            return ([node] if "followTf" in node else []) + [c for v in node.values() for c in configs_3d(v)]
        return [c for v in node for c in configs_3d(v)] if isinstance(node, list) else []

    [config] = configs_3d(layout)
    topics = config["topics"]
    for t in ("/delta/scene", "/delta/scene_trails", ROBOT_MARKERS, ROBOT_TRAILS):
        assert topics[t]["visible"] is True
    assert watched_topics() == sorted({"/delta/scene", "/delta/scene_trails", "/delta/tf", ROBOT_MARKERS, ROBOT_TRAILS,
                                       "/robot_description", "/delta/joint_states", "/delta/joint_setpoint",
                                       "/delta/ee_position", "/delta/cartesian_setpoint", "/diagnostics",
                                       "/delta/motion_status"})
