"""delta bag reindex: a bag cut at random byte offsets (as SIGKILL or a power loss leaves it) becomes a
complete bag that rosbags' AnyReader and mcap's indexed reader open, holding exactly the messages of
the complete chunks before the cut. No DDS: messages are serialized by rosbags itself."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from delta_bringup_scripts.bag.reader import BagMessage, read_bag
from delta_bringup_scripts.bag.reindex import reindex, scan
from delta_bringup_scripts.bag.writer import BagWriter, qos_profile_dict
from delta_bringup_scripts.cli import main
from delta_description.errors import InputError

STORE = get_typestore(Stores.ROS2_JAZZY)
TOPICS = {"/delta/joint_states": "sensor_msgs/msg/JointState", "/clock": "rosgraph_msgs/msg/Clock",
          "/delta/motion_status": "std_msgs/msg/String"}


def _messages(k: int) -> list[tuple[str, bytes]]:
    """Period ``k``: a joint state and a clock; every 50th period a status string too."""
    T = STORE.types
    stamp = T["builtin_interfaces/msg/Time"](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    js = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""), name=["shoulder_1", "shoulder_2", "shoulder_3"],
        position=np.array([0.001 * k, -0.5, 0.25]), velocity=np.zeros(3), effort=np.array([float(k), 0.0, 1.0]))
    out = [("/delta/joint_states", bytes(STORE.serialize_cdr(js, "sensor_msgs/msg/JointState"))),
           ("/clock", bytes(STORE.serialize_cdr(T["rosgraph_msgs/msg/Clock"](clock=stamp), "rosgraph_msgs/msg/Clock")))]
    if k % 50 == 0:
        out.append(("/delta/motion_status", bytes(STORE.serialize_cdr(T["std_msgs/msg/String"](data=f"step {k}"),
                                                                       "std_msgs/msg/String"))))
    return out


@pytest.fixture(scope="module", params=["none", "lz4"])
def full_bag(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1500 periods (3030 messages) in chunks of 4 KiB, closed: the original the cuts are made from."""
    bag = tmp_path_factory.mktemp(request.param) / "full"
    w = BagWriter(bag, chunk_size=4096, compression=request.param, custom_data={"params": "x: 1"},
                  clock=lambda: 0.0)
    for topic, type_name in TOPICS.items():
        w.add_topic(topic, type_name, [qos_profile_dict(history="unknown", depth=0)])
    for k in range(1500):
        for i, (topic, data) in enumerate(_messages(k)):
            t = 1_000_000_000 + 1000 * k + i
            w.write(topic, data, t, t - 7)
    w.close()
    return bag


def _chunk_ends(mcap: Path) -> list[tuple[int, int]]:
    """``(end offset, message count)`` of every chunk of a complete file, from its chunk index."""
    with open(mcap, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        out = []
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)  # past opcode and length
            chunk = Chunk.read(ReadDataStream(f))
            out.append((ci.chunk_start_offset + ci.chunk_length,
                        sum(isinstance(r, Message) for r in breakup_chunk(chunk))))
    return out


def _key(m: BagMessage) -> tuple[str, int, int, int, bytes]:
    return m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.data


def _check_opens_everywhere(bag: Path, expected: list[BagMessage]) -> None:
    """rosbags (metadata.yaml + summary, decoding every message), mcap's indexed reader with
    mcap_ros2's decoders, and our reader all see exactly ``expected``."""
    with AnyReader([bag]) as reader:
        got = [(c.topic, t, raw) for c, t, raw in reader.messages()]
        for c, _, raw in reader.messages():
            reader.deserialize(raw, c.msgtype)
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert [(g[0], g[1], bytes(g[2])) for g in got] == [(m.topic, m.log_time_ns, m.data) for m in expected]
    assert counts == {t: sum(m.topic == t for m in expected) for t in counts} and sum(counts.values()) == len(expected)
    [mcap] = bag.glob("*.mcap")
    with open(mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(ch.topic, m.log_time, m.publish_time, m.sequence) for _, ch, m, _ in reader.iter_decoded_messages()]
        summary = reader.get_summary()
    assert decoded == [k[:4] for k in map(_key, expected)]
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(expected)
    ours = read_bag(bag)
    assert ours.info.complete and [_key(m) for m in ours.messages] == [_key(m) for m in expected]
    assert ours.info.metadata["delta"] == {"params": "x: 1"}  # the recorder's own record is kept
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == len(expected) and meta["relative_file_paths"] == [mcap.name]


def test_cut_at_random_offsets_recovers_every_complete_chunk(full_bag: Path, tmp_path: Path) -> None:
    mcap = full_bag / "full_0.mcap"
    data = mcap.read_bytes()
    original = read_bag(full_bag).messages
    chunks = _chunk_ends(mcap)
    assert len(chunks) > 20 and sum(n for _, n in chunks) == len(original) == 3030
    rng = np.random.default_rng(14)
    cuts = sorted(int(c) for c in rng.integers(chunks[0][0] - 2000, len(data), 8))
    # inside the first chunk (nothing but the header and the 'delta' record); right after a chunk;
    # in the summary (every chunk whole)
    cuts = [chunks[0][0] - 1, *cuts, chunks[3][0], chunks[-1][0] + 5]
    for i, cut in enumerate(cuts):
        bag = tmp_path / f"cut{i}"
        bag.mkdir()
        (bag / f"{bag.name}_0.mcap").write_bytes(data[:cut])  # as a killed recorder leaves it: no metadata.yaml
        with pytest.raises(Exception), AnyReader([bag]) as r:  # noqa: B017 -- what the reindex is for
            list(r.messages())
        # the messages of the chunks that end before the cut, nothing of the one it goes through
        whole = [end for end, _ in chunks if end <= cut]
        n = sum(k for end, k in chunks if end <= cut)
        out = bag if i % 2 else tmp_path / f"fixed{i}"  # in place and to a new folder
        res = reindex(bag, None if i % 2 else out)
        assert res.messages == n and not res.was_complete and res.rewritten, (cut, res.summary())
        assert res.bytes_kept + res.bytes_dropped == cut and res.bytes_kept >= (whole[-1] if whole else 0)
        lost = f"dropped {res.bytes_dropped} bytes" if res.bytes_dropped else "nothing dropped"
        assert f"recovered {n} messages" in res.summary() and lost in res.summary()
        _check_opens_everywhere(out, original[:n])
        assert reindex(out).was_complete  # a second run finds nothing to repair


def test_complete_bag_in_place_keeps_the_file_and_writes_the_same_metadata(full_bag: Path, tmp_path: Path) -> None:
    bag = tmp_path / "full"
    shutil.copytree(full_bag, bag)
    before = (bag / "full_0.mcap").read_bytes()
    written = yaml.safe_load((bag / "metadata.yaml").read_text())
    (bag / "metadata.yaml").unlink()
    res = reindex(bag)
    assert res.was_complete and not res.rewritten and res.messages == 3030 and res.bytes_dropped == 0
    assert (bag / "full_0.mcap").read_bytes() == before
    assert yaml.safe_load((bag / "metadata.yaml").read_text()) == written  # what BagWriter.close wrote


def test_a_damaged_chunk_ends_the_recovery_there(full_bag: Path, tmp_path: Path) -> None:
    mcap = full_bag / "full_0.mcap"
    data = bytearray(mcap.read_bytes())
    chunks = _chunk_ends(mcap)
    bad_end = chunks[10][0]
    data[bad_end - 100] ^= 0xFF  # one byte inside chunk 10's records: its CRC no longer matches
    bag = tmp_path / "damaged"
    bag.mkdir()
    (bag / "damaged_0.mcap").write_bytes(bytes(data[: chunks[-1][0]]))
    res = reindex(bag, tmp_path / "fixed")
    assert res.messages == sum(n for _, n in chunks[:10]) and "damaged" in (res.reason or "")
    _check_opens_everywhere(tmp_path / "fixed", read_bag(full_bag).messages[: res.messages])


def test_a_bare_file_outside_a_bag_folder_is_repaired_without_metadata_yaml(full_bag: Path, tmp_path: Path) -> None:
    data = (full_bag / "full_0.mcap").read_bytes()
    loose = tmp_path / "loose.mcap"
    loose.write_bytes(data[: len(data) // 3])
    res = reindex(loose)
    assert res.rewritten and res.metadata_yaml is None and not (tmp_path / "metadata.yaml").exists()
    assert "metadata.yaml" not in res.summary()
    with AnyReader([loose]) as reader:  # rosbags opens a bare, complete .mcap file
        assert sum(c.msgcount for c in reader.connections) == res.messages > 0


def test_refusals(full_bag: Path, tmp_path: Path) -> None:
    data = (full_bag / "full_0.mcap").read_bytes()
    (tmp_path / "short.mcap").write_bytes(data[:20])  # magic and part of the header record
    with pytest.raises(InputError, match="before its MCAP header is complete"):
        reindex(tmp_path / "short.mcap", tmp_path / "o1")
    (tmp_path / "text.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(InputError, match="not an MCAP file"):
        reindex(tmp_path / "text.mcap", tmp_path / "o2")
    (tmp_path / "o3").mkdir()
    (tmp_path / "o3" / "x").write_text("x")
    with pytest.raises(InputError, match="exists and is not empty"):
        reindex(full_bag, tmp_path / "o3")
    assert scan(full_bag / "full_0.mcap").closed


def test_cli_reports_what_it_recovered(full_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = (full_bag / "full_0.mcap").read_bytes()
    bag = tmp_path / "killed"
    bag.mkdir()
    (bag / "killed_0.mcap").write_bytes(data[: len(data) // 2])
    assert main(["bag", "reindex", str(bag)]) == 0
    out = capsys.readouterr().out
    res = read_bag(bag)
    assert res.info.complete and f"recovered {res.info.message_count} messages on 3 topics" in out, out
    assert "metadata.yaml" in out and (bag / "metadata.yaml").is_file()
    assert main(["bag", "reindex", str(tmp_path / "nothing")]) == 2
    assert "no bag at" in capsys.readouterr().err
