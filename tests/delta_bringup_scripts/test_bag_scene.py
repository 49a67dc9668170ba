"""The robot drawn into a bag (bag/scene.py) from a synthetic run: 1 s of 1 kHz joint states along a
circle, set-points, a target's status. No DDS: inputs are serialized by rosbags; the scene is read
back with rosbags' AnyReader (which must still open the bag)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from delta_bringup_scripts.bag.scene import (
    MEASURED_ID,
    ROBOT_MARKERS,
    ROBOT_TRAILS,
    TRAIL_NAMESPACE,
    SceneSettings,
    add_scene,
)
from delta_bringup_scripts.bag.writer import BagWriter
from delta_bringup_scripts.view import scene as sc
from delta_bringup_scripts.view.markers import GOAL_ID
from delta_description import load_robot
from delta_description.errors import InputError
from delta_kinematics import DeltaKinematics

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
ROBOT = load_robot("thesis_delta")
KIN = DeltaKinematics.from_robot(ROBOT)
GOAL = [0.05, 0.05, -0.7]
N = 1000  # 1 s at 1 kHz
T0 = 1_700_000_000_000_000_000  # log times: wall clock, ns


def _path(k: np.ndarray) -> np.ndarray:
    """The tool path, (len(k), 3) m: a 50 mm circle at z = -0.7 m, one turn per second."""
    a = 2 * np.pi * k / N
    return np.column_stack([0.05 * np.cos(a), 0.05 * np.sin(a), np.full(k.shape, -0.7)])


def _stamp(k: int) -> object:
    return T["builtin_interfaces/msg/Time"](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)


def _bag(path: Path, joint_states: bool = True) -> Path:
    w = BagWriter(path, custom_data={"params": "plant_node:\n  ros__parameters:\n    robot: thesis_delta\n"})
    for topic, typ in (("/delta/joint_states", "sensor_msgs/msg/JointState"), ("/delta/motion_status",
                                                                               "std_msgs/msg/String"),
                       ("/delta/cartesian_setpoint", "trajectory_msgs/msg/MultiDOFJointTrajectory")):
        w.add_topic(topic, typ)
    theta = KIN.inverse(_path(np.arange(N)))
    status = T["std_msgs/msg/String"](data=f"accepted #1: target [{GOAL[0]}, {GOAL[1]}, {GOAL[2]}] m in 1.0 s")
    w.write("/delta/motion_status", bytes(STORE.serialize_cdr(status, "std_msgs/msg/String")), T0 + 500_000_000)
    for k in range(0, N, 50):  # a set-point chunk of 50 ticks every 50 ms, as the lockstep trajectory node sends
        pts = [T["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"](
            transforms=[T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))],
            velocities=[T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                     angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))],
            accelerations=[], time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=j * 1_000_000))
            for j, p in enumerate(_path(np.arange(k, k + 50)))]
        msg = T["trajectory_msgs/msg/MultiDOFJointTrajectory"](
            header=T["std_msgs/msg/Header"](stamp=_stamp(k), frame_id=""), joint_names=["tool"], points=pts)
        w.write("/delta/cartesian_setpoint",
                bytes(STORE.serialize_cdr(msg, "trajectory_msgs/msg/MultiDOFJointTrajectory")), T0 + k * 1_000_000)
    for k in range(N if joint_states else 0):
        js = T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](stamp=_stamp(k), frame_id=""), name=["shoulder_1", "shoulder_2",
                                                                                 "shoulder_3"],
            position=theta[k], velocity=np.zeros(3), effort=np.zeros(3))
        w.write("/delta/joint_states", bytes(STORE.serialize_cdr(js, "sensor_msgs/msg/JointState")),
                T0 + k * 1_000_000 + 300_000)
    return w.close()


def test_scene_frames_follow_the_joint_states(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "run")
    res = add_scene(bag, tmp_path / "drawn")
    assert res.robot == "thesis_delta" and res.joint_states == N
    # one frame per 1/30 s of log time, at the first joint state after each: 1 s -> 30 frames
    assert res.frames == 30 and res.trail_frames == 5
    with AnyReader([tmp_path / "drawn"]) as reader:
        conns = {c.topic: c for c in reader.connections}
        frames = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages([conns[ROBOT_MARKERS]])]
        trails = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages([conns[ROBOT_TRAILS]])]
        assert conns[ROBOT_MARKERS].msgcount == 30 and conns["/delta/joint_states"].msgcount == N
    for t, m in frames:
        head = m.markers[0].header
        k = head.stamp.sec * 1000 + head.stamp.nanosec // 1_000_000
        assert t == T0 + k * 1_000_000 + 300_000  # at the log time of the joint state it draws
        tool = next(x.pose.position for x in m.markers if x.type == 2 and x.scale.x == sc.TOOL_BALL)
        # the tool where the joint state puts it: IK then FK of the circle, to rounding
        np.testing.assert_allclose([tool.x, tool.y, tool.z], _path(np.array([k]))[0], rtol=0, atol=1e-12)
        goal = next(x for x in m.markers if x.id == GOAL_ID)
        if t >= T0 + 500_000_000:  # the accepted target's status came at 0.5 s
            assert goal.action == 0 and [goal.pose.position.x, goal.pose.position.y, goal.pose.position.z] == GOAL
        else:
            assert goal.action == 2  # DELETE: no goal yet
    last = trails[-1].markers
    assert [x.ns for x in last] == [TRAIL_NAMESPACE] * 2
    desired, measured = (np.array([[p.x, p.y, p.z] for p in x.points]) for x in last)
    assert last[MEASURED_ID].type == 4 and len(measured) >= 20  # LINE_STRIP of the drawn tool positions (~25)
    # every trail point on the circle (10 s trails: the whole run); 1e-12 m: IK then FK of doubles
    # (the round trip is ~1e-16 m here), not a physical tolerance
    for trail in (desired, measured):
        np.testing.assert_allclose(np.hypot(trail[:, 0], trail[:, 1]), 0.05, atol=1e-12)
    assert len(desired) <= SceneSettings().trail_points


def test_a_bag_with_a_scene_is_left_alone_and_one_without_joint_states_refused(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "run")
    assert add_scene(bag).rewrite is not None
    before = next(bag.glob("*.mcap")).read_bytes()
    again = add_scene(bag)
    assert again.rewrite is None and again.already == 30 and "left as it is" in again.summary()
    assert next(bag.glob("*.mcap")).read_bytes() == before
    with pytest.raises(InputError, match="no joint state on /delta/joint_states"):
        add_scene(_bag(tmp_path / "empty", joint_states=False))
    with pytest.raises(InputError, match="scene rate must be within"):
        SceneSettings(rate_hz=0.0)
    with pytest.raises(InputError, match="trail rate must be within"):
        SceneSettings(rate_hz=10.0, trail_rate_hz=20.0)
