"""The JointState CDR fast path against rclpy's own serializer (the oracle)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from delta_description.errors import InputError
from delta_description.ros.cdr import decode_joint_state, encode_joint_state
from delta_description.ros.convert import joint_state_arrays, joint_state_msg

PRESENCE = list(itertools.product([False, True], repeat=3))


def _same(a: tuple, b: tuple) -> bool:
    return a[0] == b[0] and all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a[1:], b[1:], strict=True))


@pytest.mark.parametrize("present", PRESENCE)
def test_encoded_bytes_deserialize_to_the_message_joint_state_msg_builds(present: tuple[bool, bool, bool],
                                                                         rng: np.random.Generator) -> None:
    for _ in range(25):
        t_ns = int(rng.integers(0, (2**31 - 1) * 10**9))
        fields = [rng.normal(scale=3.0, size=3) if p else None for p in present]
        assert deserialize_message(encode_joint_state(t_ns, *fields), JointState) == joint_state_msg(t_ns, *fields)


@pytest.mark.parametrize("present", PRESENCE)
def test_decoding_rclpys_bytes_equals_joint_state_arrays(present: tuple[bool, bool, bool],
                                                         rng: np.random.Generator) -> None:
    for _ in range(25):
        t_ns = int(rng.integers(0, (2**31 - 1) * 10**9))
        msg = joint_state_msg(t_ns, *[rng.normal(size=3) if p else None for p in present])
        assert _same(decode_joint_state(serialize_message(msg), need=""), joint_state_arrays(msg, need=""))


def test_other_layouts_take_the_general_path_with_the_same_result(rng: np.random.Generator) -> None:
    q = rng.normal(size=3)
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.header.frame_id = "base_link"
    msg.name = ["shoulder_3", "shoulder_1", "shoulder_2"]  # another order: matched by name
    msg.position = [q[2], q[0], q[1]]
    got = decode_joint_state(serialize_message(msg), need="p")
    assert got[0] == 12 * 10**9 + 345
    np.testing.assert_array_equal(got[1], q)
    assert np.isnan(got[2]).all() and np.isnan(got[3]).all()


@pytest.mark.parametrize(("field", "need", "match"), [
    ("position", "p", "position must be finite"),
    ("effort", "e", "effort must be finite"),
])
def test_non_finite_values_are_refused_naming_the_field(field: str, need: str, match: str) -> None:
    values = {"position": None, "velocity": None, "effort": None}
    values[field] = np.array([0.0, math.nan, 1.0])
    with pytest.raises(InputError, match=match):
        decode_joint_state(encode_joint_state(5, **values), need=need)


def test_a_required_empty_field_and_garbage_are_refused() -> None:
    with pytest.raises(InputError, match="effort is empty but required"):
        decode_joint_state(encode_joint_state(5, position=np.zeros(3)), need="e")
    good = encode_joint_state(5, np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match="not a sensor_msgs/JointState"):
        decode_joint_state(good[:40], need="p")
    with pytest.raises(InputError):
        encode_joint_state(-1, np.zeros(3))


# ----- set-point chunks ------------------------------------------------------------------------------
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory  # noqa: E402

from delta_description.ros.cdr import (  # noqa: E402
    decode_cartesian_setpoint,
    decode_joint_setpoint,
    encode_cartesian_setpoint,
    encode_joint_setpoint,
)
from delta_description.ros.convert import (  # noqa: E402
    cartesian_setpoint_arrays,
    cartesian_setpoint_msg,
    joint_setpoint_arrays,
    joint_setpoint_msg,
)


@pytest.mark.parametrize("n", [1, 2, 3, 50, 101])  # odd and even: a point's doubles align differently
def test_chunks_encode_to_the_messages_and_decode_like_the_arrays_functions(n: int, rng: np.random.Generator) -> None:
    q, qd, qdd = rng.normal(size=(3, n, 3))
    offsets = np.sort(rng.integers(0, 5 * 10**9, n))
    t_ns, dt_ns = int(rng.integers(0, 10**15)), 1_000_000
    joint, cart = joint_setpoint_msg(t_ns, offsets, q, qd, qdd), cartesian_setpoint_msg(t_ns, dt_ns, q, qd, qdd)
    assert deserialize_message(encode_joint_setpoint(t_ns, offsets, q, qd, qdd), JointTrajectory) == joint
    assert deserialize_message(encode_cartesian_setpoint(t_ns, dt_ns, q, qd, qdd), MultiDOFJointTrajectory) == cart
    assert _same(decode_joint_setpoint(serialize_message(joint)), joint_setpoint_arrays(joint))
    assert _same(decode_cartesian_setpoint(serialize_message(cart)), cartesian_setpoint_arrays(cart))


def test_chunks_in_other_layouts_or_with_bad_values_get_the_general_checks(rng: np.random.Generator) -> None:
    q = rng.normal(size=(2, 3))
    msg = joint_setpoint_msg(5, [0, 10], q, q, q)
    msg.joint_names = ["shoulder_2", "shoulder_1", "shoulder_3"]  # another order: the general path maps it
    got = decode_joint_setpoint(serialize_message(msg))
    np.testing.assert_array_equal(got[2], q[:, [1, 0, 2]])
    bad = q.copy()
    bad[1, 2] = math.inf
    with pytest.raises(InputError, match="not finite"):
        decode_joint_setpoint(encode_joint_setpoint(5, [0, 10], bad, q, q))
    with pytest.raises(InputError, match="acceleration of point 1 is not finite"):
        decode_cartesian_setpoint(encode_cartesian_setpoint(5, 10, q, q, bad))
    with pytest.raises(InputError, match=r"must all be \(N, 3\)"):
        encode_joint_setpoint(5, [0], np.zeros((1, 3)), np.zeros((2, 3)), np.zeros((1, 3)))
    with pytest.raises(InputError, match="not a trajectory_msgs/JointTrajectory"):
        decode_joint_setpoint(encode_joint_setpoint(5, [0, 10], q, q, q)[:60])


@pytest.mark.parametrize("frame_id", ["base_link", "", "a_frame"])
def test_point_stamped_bytes_deserialize_to_point_stamped_msg(frame_id: str, rng: np.random.Generator) -> None:
    from geometry_msgs.msg import PointStamped

    from delta_description.ros.cdr import encode_point_stamped
    from delta_description.ros.convert import point_stamped_msg

    for _ in range(20):
        t_ns, p = int(rng.integers(0, 10**15)), rng.normal(size=3)
        assert deserialize_message(encode_point_stamped(t_ns, p, frame_id), PointStamped) == \
            point_stamped_msg(t_ns, p, frame_id)
