"""A rosbag2-compatible MCAP bag writer for raw serialized (CDR) messages. ROS-free.

A bag is a folder ``NAME/`` holding ``NAME_0.mcap`` and, once closed, ``metadata.yaml``
(rosbag2 metadata version 9). The MCAP file follows rosbag2's MCAP storage plugin:

* header profile ``ros2``;
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, the ``.msg`` text
  with its dependencies (:func:`~delta_bringup_scripts.bag.schema.message_type`);
* one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  publishers' QoS as rosbag2 writes it, YAML) and ``topic_type_hash`` (RIHS01);
* message records: log time = receive time, publish time = the publisher's source time (ns);
* on close, a metadata record ``rosbag2`` with ``serialized_metadata`` (the YAML of
  ``metadata.yaml``), the summary section and the footer.

Durability: messages go into chunks of at most ``chunk_size`` bytes; at least every
``flush_period_s`` the open chunk is closed and the file flushed to the OS, so a writer killed
with SIGKILL leaves a file whose every finished chunk is readable
(:class:`~delta_bringup_scripts.bag.reader.BagReader` reads it and reports the truncation).
"""

from __future__ import annotations

import io
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from delta_bringup_scripts.bag.schema import message_type
from delta_description.errors import InputError

#: rosbag2 metadata version written (ROS 2 Jazzy).
METADATA_VERSION = 9
#: rosbag2's encoding of an infinite QoS duration (RMW_DURATION_INFINITE as sec/nsec).
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
LIBRARY = "delta_bringup_scripts.bag (python mcap writer), rosbag2 layout"


def qos_profile_dict(history: str = "keep_last", depth: int = 10, reliability: str = "reliable",
                     durability: str = "volatile", deadline_ns: int | None = None,
                     lifespan_ns: int | None = None, liveliness: str = "automatic",
                     liveliness_lease_duration_ns: int | None = None,
                     avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One QoS profile as rosbag2 (metadata version 9) writes it; ``None`` durations = infinite.

    Policy names are rclpy's enum names in lower case (``keep_last``, ``reliable``,
    ``transient_local``, ``automatic``, ``unknown``, ...).
    """

    def dur(ns: int | None) -> dict[str, int]:
        if ns is None or ns >= 9223372036854775807:
            return dict(INFINITE_DURATION)
        return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}

    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": dur(deadline_ns), "lifespan": dur(lifespan_ns), "liveliness": liveliness,
            "liveliness_lease_duration": dur(liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions)}


class _NoAliasDumper(yaml.SafeDumper):
    """Write every value out (no ``&id001`` anchors): rosbag2's YAML parser and humans prefer it."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_yaml(data: Any) -> str:
    """Block-style YAML without anchors, keys in insertion order."""
    return yaml.dump(data, Dumper=_NoAliasDumper, default_flow_style=False, sort_keys=False)


def qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (YAML list, block style)."""
    if not profiles:
        return ""
    return dump_yaml([dict(p) for p in profiles]).strip()


#: One topic of :func:`bag_metadata`: name, type (``pkg/msg/Type``), RIHS01 hash, offered QoS profiles
#: (:func:`qos_profile_dict` mappings), message count.
TopicCount = tuple[str, str, str, Sequence[Mapping[str, Any]], int]


def bag_metadata(file_name: str, topics: Sequence[TopicCount], start_ns: int | None, end_ns: int | None,
                 custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (metadata version 9) of a one-file bag.

    ``start_ns``/``end_ns``: the first and last log time (``None``: no message).
    """
    start = start_ns or 0
    duration = 0 if end_ns is None else end_ns - start
    count = sum(t[4] for t in topics)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": type_name, "serialization_format": "cdr",
                                "offered_qos_profiles": [dict(q) for q in qos], "type_description_hash": type_hash},
             "message_count": n}
            for name, type_name, type_hash, qos, n in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": dict(custom_data or {}) or None,
        "ros_distro": "jazzy",
    }


def write_metadata_yaml(directory: Path, info: Mapping[str, Any]) -> Path:
    """Write ``directory/metadata.yaml`` from a :func:`bag_metadata` mapping (atomically: a temporary
    file renamed over it)."""
    tmp = directory / "metadata.yaml.tmp"
    tmp.write_text(dump_yaml({"rosbag2_bagfile_information": dict(info)}), encoding="utf-8")
    return tmp.replace(directory / "metadata.yaml")


#: An MCAP message record's opcode, length and fixed fields (channel, sequence, log, publish time).
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")


class _ChunkAppender:
    """Message records appended straight into the open chunk of an ``mcap.writer.Writer``.

    ``Writer.add_message`` costs ~8 us per message in Python (a record object, six buffer writes,
    a seek back for the length); this writes the same bytes with one ``struct.pack`` and keeps
    the writer's chunk, message index and statistics exactly as ``add_message`` would, closing
    the chunk at the same message (``test_bag_format`` checks the files are byte-identical).
    It uses the writer's private state: :meth:`of` returns ``None`` when that is not what this
    code knows (another mcap version), and the writer then falls back to ``add_message``.
    """

    def __init__(self, chunk: Any, statistics: Any, finalize: Callable[[], None], chunk_size: int) -> None:
        from mcap.records import MessageIndex

        self._chunk = chunk
        self._stats = statistics
        self._finalize = finalize
        self._chunk_size = chunk_size
        self._index = MessageIndex

    @classmethod
    def of(cls, writer: Any, chunk_size: int) -> _ChunkAppender | None:
        """The appender for a fresh chunked ``writer``, or ``None`` if its internals are unknown."""
        from mcap._chunk_builder import ChunkBuilder
        from mcap.data_stream import RecordBuilder

        state = vars(writer)
        chunk = state.get("_Writer__chunk_builder")
        stats = state.get("_Writer__statistics")
        finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
        known = (type(chunk) is ChunkBuilder and type(chunk.record_writer) is RecordBuilder
                 and isinstance(vars(chunk.record_writer).get("_buffer"), io.BytesIO)
                 and state.get("_Writer__chunk_size") == chunk_size and callable(finalize)
                 and all(hasattr(stats, a) for a in ("message_count", "message_start_time", "message_end_time",
                                                     "channel_message_counts"))
                 and all(hasattr(chunk, a) for a in ("num_messages", "message_start_time", "message_end_time",
                                                     "message_indices")))
        if not known or finalize is None:
            return None
        return cls(chunk, stats, finalize, chunk_size)

    def append(self, channel: int, messages: Sequence[tuple[int, bytes, int, int | None]], seq: int,
               lo: int, hi: int) -> int:
        """Append ``(log_time, data, publish_time, sequence)`` records (as ``BagWriter.write_batch``
        documents them; ``lo``/``hi``: their first and last log time) to ``channel``; returns the
        last sequence number."""
        cb, pack, limit = self._chunk, _MESSAGE_HEAD.pack, self._chunk_size
        buf = cb.record_writer._buffer
        index = cb.message_indices.get(channel)
        records = None if index is None else index.records
        n, start, end = cb.num_messages, cb.message_start_time, cb.message_end_time
        for log_time, data, pub, sequence in messages:
            seq = seq + 1 if sequence is None else sequence
            if records is None:
                index = cb.message_indices[channel] = self._index(channel_id=channel, records=[])
                records = index.records
            if n == 0 or log_time < start:
                start = log_time
            end = max(end, log_time)
            n += 1
            offset = buf.tell()
            records.append((log_time, offset))
            buf.write(pack(5, 22 + len(data), channel, seq & 0xFFFFFFFF, log_time, pub if pub > 0 else log_time))
            buf.write(data)
            if offset + 31 + len(data) > limit:  # the writer closes the chunk after this message
                cb.num_messages, cb.message_start_time, cb.message_end_time = n, start, end
                self._finalize()
                buf = cb.record_writer._buffer
                records = None
                n, start, end = cb.num_messages, cb.message_start_time, cb.message_end_time
        cb.num_messages, cb.message_start_time, cb.message_end_time = n, start, end
        st = self._stats
        st.message_start_time = lo if st.message_count == 0 else min(lo, st.message_start_time)
        st.message_end_time = max(st.message_end_time, hi)
        st.channel_message_counts[channel] += len(messages)
        st.message_count += len(messages)
        return seq


@dataclass
class _Topic:
    name: str
    type_name: str
    type_hash: str
    qos: list[dict[str, Any]]
    channel_id: int
    count: int = 0
    sequence: int = 0


@dataclass
class BagStats:
    """What a writer wrote: messages per topic, first/last log time (ns), chunks flushed."""

    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    flushes: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class BagWriter:
    """Write raw CDR messages to a new rosbag2-layout MCAP bag folder (see the module docstring).

    Args:
        directory: the bag folder to create (must not exist, or be empty).
        chunk_size: close a chunk once it holds this many bytes (uncompressed).
        flush_period_s: close the open chunk and flush the file at least this often (wall time).
        compression: ``"none"`` or ``"lz4"`` (chunk compression; rosbags and the MCAP tools read both).
        custom_data: string key/values stored in ``metadata.yaml`` ``custom_data`` and as an MCAP
            metadata record ``delta`` at the start of the file (so a truncated bag keeps them).
        clock: monotonic clock for the flush period (tests inject one).
    """

    def __init__(self, directory: Path | str, *, chunk_size: int = 256 * 1024, flush_period_s: float = 0.5,
                 compression: str = "none", custom_data: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        from mcap.writer import CompressionType, Writer

        if chunk_size < 1024:
            raise InputError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        if not flush_period_s > 0:
            raise InputError(f"flush_period_s must be > 0 s, got {flush_period_s!r}")
        kinds = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4}
        if compression not in kinds:
            raise InputError(f"compression must be one of {sorted(kinds)}, got {compression!r}")
        self.directory = Path(directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise InputError(f"bag folder {self.directory} exists and is not empty")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / f"{self.directory.name}_0.mcap"
        self.compression = compression
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._clock = clock
        self._flush_period = float(flush_period_s)
        self._file: io.BufferedWriter = open(self.path, "xb")  # noqa: SIM115 -- closed in close()
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
        self._chunks = _ChunkAppender.of(self._mcap, chunk_size)
        self._mcap.start(profile="ros2", library=LIBRARY)
        if self.custom_data:
            self._mcap.add_metadata("delta", self.custom_data)
        self._file.flush()
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self.stats = BagStats()
        self._last_flush = clock()
        self.closed = False

    # ----- topics and messages -------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """Topic -> type of every registered topic."""
        return {t.name: t.type_name for t in self._topics.values()}

    def add_topic(self, topic: str, type_name: str, offered_qos: Sequence[Mapping[str, Any]] = ()) -> None:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``) with its publishers' QoS profiles.

        Raises:
            InputError: the topic is already registered with another type, or the type's
                interface files cannot be found.
        """
        self._check_open()
        old = self._topics.get(topic)
        if old is not None:
            if old.type_name != type_name:
                raise InputError(f"topic {topic} is recorded as {old.type_name}, not {type_name}")
            return
        mt = message_type(type_name)
        schema_id = self._schemas.get(mt.name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(mt.name, "ros2msg", mt.definition.encode("utf-8"))
            self._schemas[mt.name] = schema_id
        qos = [dict(p) for p in offered_qos]
        channel_id = self._mcap.register_channel(
            topic, "cdr", schema_id, {"offered_qos_profiles": qos_yaml(qos), "topic_type_hash": mt.type_hash})
        self._topics[topic] = _Topic(topic, mt.name, mt.type_hash, qos, channel_id)
        self.stats.counts[topic] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int | None = None) -> None:
        """Append one serialized message (``data``: the CDR bytes as received).

        Raises:
            InputError: unregistered topic or negative time.
        """
        self._check_open()
        t = self._topics.get(topic)
        if t is None:
            raise InputError(f"topic {topic} is not registered in the bag (add_topic first)")
        if log_time_ns < 0:
            raise InputError(f"log time must be >= 0 ns, got {log_time_ns}")
        t.count += 1
        t.sequence = (t.sequence + 1) if sequence is None else int(sequence)
        pub = log_time_ns if publish_time_ns is None or publish_time_ns <= 0 else int(publish_time_ns)
        self._mcap.add_message(t.channel_id, int(log_time_ns), bytes(data), pub, t.sequence & 0xFFFFFFFF)
        st = self.stats
        st.counts[topic] += 1
        st.start_ns = log_time_ns if st.start_ns is None else min(st.start_ns, log_time_ns)
        st.end_ns = log_time_ns if st.end_ns is None else max(st.end_ns, log_time_ns)
        self.flush_if_due()

    def write_batch(self, topic: str, messages: Sequence[tuple[int, bytes, int, int | None]]) -> None:
        """Append several messages of one topic, each ``(log_time_ns, data, publish_time_ns, sequence)``.

        Writes exactly the records that :meth:`write` called once per message, in order, writes
        (publish time <= 0: the log time; sequence ``None``: the topic's previous one + 1), with
        the bookkeeping (counts, first/last log time, flush check) done once per batch: the
        recorder's hot path.

        Raises:
            InputError: unregistered topic or a negative log time (then nothing is written).
        """
        self._check_open()
        t = self._topics.get(topic)
        if t is None:
            raise InputError(f"topic {topic} is not registered in the bag (add_topic first)")
        if not messages:
            return
        lo = min(m[0] for m in messages)
        hi = max(m[0] for m in messages)
        if lo < 0:
            raise InputError(f"log time must be >= 0 ns, got {lo}")
        if self._chunks is not None:
            t.sequence = self._chunks.append(t.channel_id, messages, t.sequence, lo, hi)
        else:
            add = self._mcap.add_message
            channel = t.channel_id
            seq = t.sequence
            for log_time, data, pub, sequence in messages:
                seq = seq + 1 if sequence is None else sequence
                add(channel, log_time, data, pub if pub > 0 else log_time, seq & 0xFFFFFFFF)
            t.sequence = seq
        n = len(messages)
        t.count += n
        st = self.stats
        st.counts[topic] += n
        st.start_ns = lo if st.start_ns is None else min(st.start_ns, lo)
        st.end_ns = hi if st.end_ns is None else max(st.end_ns, hi)
        self.flush_if_due()

    def flush_if_due(self) -> bool:
        """Flush when ``flush_period_s`` has passed since the last flush; True if it flushed."""
        if self.closed or self._clock() - self._last_flush < self._flush_period:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        self._check_open()
        self._mcap.flush()
        self._file.flush()
        self._last_flush = self._clock()
        self.stats.flushes += 1

    # ----- closing --------------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping of ``metadata.yaml`` for what was written."""
        st = self.stats
        return bag_metadata(self.path.name, [(t.name, t.type_name, t.type_hash, t.qos, t.count)
                                             for t in self._topics.values()],
                            st.start_ns, st.end_ns, self.custom_data)

    def close(self) -> Path:
        """Finish the MCAP file (rosbag2 metadata record, summary, footer), write ``metadata.yaml``.

        Returns the bag folder. Idempotent.
        """
        if self.closed:
            return self.directory
        info = self.metadata()
        text = dump_yaml(info)
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": text.strip()})
        self._mcap.finish()
        self._file.flush()
        self._file.close()
        write_metadata_yaml(self.directory, info)
        self.closed = True
        return self.directory

    def _check_open(self) -> None:
        if self.closed:
            raise InputError(f"bag {self.directory} is closed")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def default_bag_name(now: float | None = None) -> str:
    """``delta_<YYYYmmdd_HHMMSS>`` (local time)."""
    return time.strftime("delta_%Y%m%d_%H%M%S", time.localtime(now))


def new_bag_dir(parent: Path | str, now: float | None = None) -> Path:
    """A fresh bag folder under ``parent``: ``delta_<timestamp>``, with ``_2``, ``_3``... if taken."""
    parent = Path(parent)
    base = default_bag_name(now)
    path = parent / base
    n = 2
    while path.exists():
        path = parent / f"{base}_{n}"
        n += 1
    return path
