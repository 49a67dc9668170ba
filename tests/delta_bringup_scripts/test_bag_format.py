"""Bag format: schemas, type hashes, rosbag2 layout read back by the independent ``rosbags`` reader,
and a cut file read up to the cut by ours. No DDS: messages are serialized by rosbags itself."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from delta_bringup_scripts.bag.reader import read_bag
from delta_bringup_scripts.bag.schema import SEPARATOR, message_type
from delta_bringup_scripts.bag.writer import BagWriter, qos_profile_dict
from delta_description.errors import InputError

STORE = get_typestore(Stores.ROS2_JAZZY)
#: Every type the suite publishes or a bag carries (and what a recording of /rosout or parameter
#: events would): their hashes must be the ones the publishers announce.
TYPES = ["sensor_msgs/msg/JointState", "trajectory_msgs/msg/JointTrajectory",
         "trajectory_msgs/msg/MultiDOFJointTrajectory", "geometry_msgs/msg/PointStamped",
         "rosgraph_msgs/msg/Clock", "diagnostic_msgs/msg/DiagnosticArray", "std_msgs/msg/String",
         "geometry_msgs/msg/Point", "geometry_msgs/msg/Vector3Stamped", "visualization_msgs/msg/MarkerArray",
         "lifecycle_msgs/msg/TransitionEvent", "rcl_interfaces/msg/Log", "rcl_interfaces/msg/ParameterEvent"]


def _installed_hash(type_name: str) -> str:
    """The RIHS01 hash rosidl generated for the installed message package (the one the publishers'
    type support announces), from ``share/<pkg>/msg/<Type>.json``."""
    pkg, _, name = type_name.split("/")
    data = json.loads((Path(sys.prefix) / "share" / pkg / "msg" / f"{name}.json").read_text())
    return next(str(e["hash_string"]) for e in data["type_hashes"] if e["type_name"] == type_name)


@pytest.mark.parametrize("type_name", TYPES)
def test_type_hash_is_the_installed_packages_hash(type_name: str) -> None:
    assert message_type(type_name).type_hash == _installed_hash(type_name)


def _reparsed_hash(definition: str, type_name: str) -> str:
    """What rosbags' AnyReader checks when it opens a bag: the hash of the stored definition."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, type_name))
    return str(store.hash_rihs01(type_name))


def test_schema_lists_dependencies_depth_first() -> None:
    mt = message_type("trajectory_msgs/msg/JointTrajectory")
    lines = mt.definition.splitlines()
    deps = [(lines[i - 1], line[5:]) for i, line in enumerate(lines) if line.startswith("MSG: ")]
    assert deps == [(SEPARATOR, "std_msgs/Header"), (SEPARATOR, "builtin_interfaces/Time"),
                    (SEPARATOR, "trajectory_msgs/JointTrajectoryPoint"), (SEPARATOR, "builtin_interfaces/Duration")]
    assert _reparsed_hash(mt.definition, mt.name) == mt.type_hash
    with pytest.raises(InputError, match="pkg/msg/Type"):
        message_type("not a type")


def test_a_type_outside_the_jazzy_store_comes_from_its_installed_msg_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    msg = tmp_path / "share" / "delta_test_msgs" / "msg"
    msg.mkdir(parents=True)
    (msg / "Sample.msg").write_text("# a comment\nuint8 MODE=3\nstd_msgs/Header header\nInner[] inner\nfloat64[3] v\n")
    (msg / "Inner.msg").write_text("int32 a\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    mt = message_type("delta_test_msgs/msg/Sample")
    assert "\nMSG: delta_test_msgs/Inner\nint32 a\n" in mt.definition and "uint8 MODE=3" in mt.definition
    assert mt.type_hash.startswith("RIHS01_") and _reparsed_hash(mt.definition, mt.name) == mt.type_hash
    with pytest.raises(InputError, match="delta_test_msgs/msg/Missing is neither a ROS 2 Jazzy type nor installed"):
        message_type("delta_test_msgs/msg/Missing")


def _joint_state(k: int) -> tuple[bytes, list[float]]:
    JS = STORE.types["sensor_msgs/msg/JointState"]
    Header, Time = STORE.types["std_msgs/msg/Header"], STORE.types["builtin_interfaces/msg/Time"]
    pos = [0.001 * k, -0.5 + 1e-7 * k, np.pi / (k + 1)]
    msg = JS(header=Header(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=""),
             name=["shoulder_1", "shoulder_2", "shoulder_3"], position=np.array(pos), velocity=np.zeros(3),
             effort=np.array([1.0, 2.0, 3.0 * k]))
    return bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")), pos


def _write(path: Path, n: int, chunk_size: int = 4096) -> list[list[float]]:
    w = BagWriter(path, chunk_size=chunk_size, custom_data={"params": "x: 1"})
    w.add_topic("/delta/joint_states", "sensor_msgs/msg/JointState",
                [qos_profile_dict(history="unknown", depth=0, durability="volatile")])
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos_profile_dict(history="unknown", depth=0)])
    Clock, Time = STORE.types["rosgraph_msgs/msg/Clock"], STORE.types["builtin_interfaces/msg/Time"]
    sent = []
    for k in range(n):
        data, pos = _joint_state(k)
        w.write("/delta/joint_states", data, 1_000_000_000 + 10 * k, 1_000_000_000 + 10 * k - 3, sequence=k + 1)
        clock = bytes(STORE.serialize_cdr(Clock(clock=Time(sec=0, nanosec=k)), "rosgraph_msgs/msg/Clock"))
        w.write("/clock", clock, 1_000_000_000 + 10 * k + 1)
        sent.append(pos)
    w.close()
    return sent


def test_complete_bag_reads_with_rosbags(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    sent = _write(bag, 500)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["message_count"] == 1000
    assert meta["relative_file_paths"] == ["run_0.mcap"]
    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {"/delta/joint_states": "sensor_msgs/msg/JointState",
                                                            "/clock": "rosgraph_msgs/msg/Clock"}
        assert conns["/delta/joint_states"].msgcount == 500
        qos = conns["/delta/joint_states"].ext.offered_qos_profiles[0]
        assert qos.reliability.name == "RELIABLE" and qos.durability.name == "VOLATILE" and qos.depth == 0
        assert conns["/delta/joint_states"].digest == STORE.hash_rihs01("sensor_msgs/msg/JointState")
        got = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages([conns["/delta/joint_states"]])]
    assert len(got) == 500
    np.testing.assert_array_equal(np.stack([g.position for g in got]), np.array(sent))
    assert got[123].effort[2] == 369.0 and got[7].header.stamp.nanosec == 7_000_000
    ours = read_bag(bag)
    assert ours.info.complete and ours.info.truncation is None and ours.info.profile == "ros2"
    assert ours.info.metadata["delta"]["params"] == "x: 1"
    assert "serialized_metadata" in ours.info.metadata["rosbag2"]
    first = ours.by_topic("/delta/joint_states")[0]
    assert (first.log_time_ns, first.publish_time_ns, first.sequence) == (1_000_000_000, 999_999_997, 1)


def test_cut_bag_reads_up_to_the_cut(tmp_path: Path) -> None:
    bag = tmp_path / "full"
    sent = _write(bag, 2000, chunk_size=8192)
    data = (bag / "full_0.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes(data[: int(len(data) * 0.6)])  # as a SIGKILL leaves it: no metadata.yaml
    with pytest.raises(Exception), AnyReader([cut]) as r:  # noqa: B017 -- rosbags refuses a bag without footer
        list(r.messages())
    res = read_bag(cut)
    assert not res.info.complete and res.info.truncation
    js = res.by_topic("/delta/joint_states")
    assert 0.4 * 2000 < len(js) < 0.65 * 2000  # everything but the chunk that was cut
    pos = np.stack([res.decode(m).position for m in js])
    np.testing.assert_array_equal(pos, np.array(sent[: len(js)]))  # the first messages, in order, intact


def test_writer_refuses_bad_use(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "b")
    with pytest.raises(InputError, match="not registered"):
        w.write("/x", b"\x00\x01\x00\x00", 1)
    w.add_topic("/x", "std_msgs/msg/String")
    with pytest.raises(InputError, match="recorded as"):
        w.add_topic("/x", "sensor_msgs/msg/JointState")
    w.close()
    with pytest.raises(InputError, match="not empty"):
        BagWriter(tmp_path / "b")
    with pytest.raises(InputError, match="no bag"):
        read_bag(tmp_path / "nothing")


def _equal_bags(tmp_path: Path, batched: bool, compression: str = "none", fast: bool = True) -> bytes:
    """One bag of 3000 JointStates and 3000 Clocks (interleaved in runs of 7 / 5 messages, one
    sequence left to the writer, one publish time unknown), written per message (mcap's own
    ``Writer.add_message``) or in batches (the writer's direct chunk appends, or with ``fast``
    off ``add_message`` again); returns the MCAP file's bytes. The clock never advances: no
    time-driven flush, so only the chunk size closes chunks."""
    bag = tmp_path / f"{batched}{compression}{fast}" / "run"  # same name: metadata.yaml names the file
    w = BagWriter(bag, chunk_size=8192, compression=compression, custom_data={"params": "x: 1"}, clock=lambda: 0.0)
    if fast:
        assert w._chunks is not None  # this mcap version's internals are the ones the appender knows
    else:
        w._chunks = None
    w.add_topic("/delta/joint_states", "sensor_msgs/msg/JointState", [qos_profile_dict(history="unknown", depth=0)])
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos_profile_dict(history="unknown", depth=0)])
    Clock, Time = STORE.types["rosgraph_msgs/msg/Clock"], STORE.types["builtin_interfaces/msg/Time"]
    js = [(1_000_000 + 10 * k, _joint_state(k)[0], 0 if k == 5 else 999_000 + 10 * k, None if k == 9 else k + 1)
          for k in range(3000)]
    clock = [(1_000_003 + 10 * k, bytes(STORE.serialize_cdr(Clock(clock=Time(sec=0, nanosec=k)),
                                                            "rosgraph_msgs/msg/Clock")), 0, None)
             for k in range(3000)]
    i = j = 0
    while i < len(js) or j < len(clock):
        for topic, items, start, run in (("/delta/joint_states", js, i, 7), ("/clock", clock, j, 5)):
            part = items[start:start + run]
            if batched:
                w.write_batch(topic, part)
            else:
                for log, data, pub, seq in part:
                    w.write(topic, data, log, pub, seq)
        i, j = i + 7, j + 5
    w.close()
    return (bag / f"{bag.name}_0.mcap").read_bytes()


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_write_batch_writes_the_same_bytes_as_write(tmp_path: Path, compression: str) -> None:
    single = _equal_bags(tmp_path, False, compression)
    assert len(single) > 8192 * (50 if compression == "none" else 5)  # many chunks, each closed by size
    assert _equal_bags(tmp_path, True, compression) == single
    assert _equal_bags(tmp_path, True, compression, fast=False) == single
    bag = read_bag(tmp_path / f"True{compression}True" / "run")
    js = bag.by_topic("/delta/joint_states")
    assert len(js) == 3000 and bag.info.complete
    assert js[5].publish_time_ns == js[5].log_time_ns  # unknown publish time: the receive time
    assert [m.sequence for m in js[8:11]] == [9, 10, 11]  # the writer's own count filled the gap


def test_write_batch_refuses_bad_input_and_writes_nothing(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "b")
    with pytest.raises(InputError, match="not registered"):
        w.write_batch("/x", [(1, b"\x00\x01\x00\x00", 1, 1)])
    w.add_topic("/x", "std_msgs/msg/String")
    with pytest.raises(InputError, match="log time must be >= 0 ns, got -1"):
        w.write_batch("/x", [(5, b"\x00\x01\x00\x00", 1, 1), (-1, b"\x00\x01\x00\x00", 1, 2)])
    w.write_batch("/x", [])
    assert w.stats.message_count == 0 and w.stats.start_ns is None
    w.close()
    assert read_bag(tmp_path / "b").info.message_count == 0
