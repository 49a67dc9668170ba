"""Read a bag written by :class:`~delta_bringup_scripts.bag.writer.BagWriter` (or by rosbag2), complete or cut short.

The MCAP file is read as a stream, record by record (chunks decompressed and CRC-checked), so a
file without summary and footer -- a recorder killed with SIGKILL, a disk that filled up -- is
read up to its last complete chunk. :attr:`BagInfo.complete` tells which case it was and
:attr:`BagInfo.truncation` says where and why reading stopped (``delta bag reindex`` makes such a
file whole again: :mod:`.reindex`). ROS-free: messages are decoded with the ``rosbags`` CDR
deserializer from the schemas stored in the bag itself.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from delta_description.errors import InputError


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: topic, type, receive (log) and publish times (ns), raw CDR bytes."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass
class TopicInfo:
    """A recorded topic: type, message count, channel metadata (QoS YAML, type hash)."""

    name: str
    type_name: str
    count: int = 0
    offered_qos_profiles: str = ""
    type_hash: str = ""


@dataclass
class BagInfo:
    """What a bag holds and whether it was closed properly."""

    path: Path
    mcap_path: Path
    complete: bool
    truncation: str | None
    profile: str
    library: str
    topics: dict[str, TopicInfo]
    schemas: dict[str, str]
    metadata: dict[str, dict[str, str]]
    has_metadata_yaml: bool
    message_count: int
    start_ns: int | None
    end_ns: int | None
    file_size: int

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) * 1e-9

    def summary(self) -> str:
        """A few lines for the terminal."""
        state = "complete" if self.complete else f"TRUNCATED ({self.truncation})"
        lines = [f"bag {self.path}: {state}; {self.message_count} messages over {self.duration_s:.3f} s, "
                 f"{len(self.topics)} topics, {self.file_size / 1e6:.2f} MB"]
        for t in sorted(self.topics.values(), key=lambda t: t.name):
            lines.append(f"  {t.name:32s} {t.type_name:40s} {t.count:8d}")
        return "\n".join(lines)


@dataclass
class Bag:
    """A bag read into memory: :attr:`info` and :attr:`messages` in file order."""

    info: BagInfo
    messages: list[BagMessage] = field(default_factory=list)
    _decoders: dict[str, Callable[[bytes], Any]] = field(default_factory=dict, repr=False)

    def by_topic(self, topic: str) -> list[BagMessage]:
        return [m for m in self.messages if m.topic == topic]

    def decode(self, msg: BagMessage) -> Any:
        """The message as a ``rosbags`` dataclass (fields named as in the .msg)."""
        dec = self._decoders.get(msg.type_name)
        if dec is None:
            dec = make_decoder(self.info.schemas, msg.type_name)
            self._decoders[msg.type_name] = dec
        return dec(msg.data)


def mcap_file(path: Path | str) -> Path:
    """The ``.mcap`` file of a bag folder (``metadata.yaml``'s file, else the single ``*.mcap``) or file.

    Raises:
        InputError: no such file/folder, or a folder with no or several MCAP files and no metadata.
    """
    p = Path(path)
    if p.is_file():
        return p
    if not p.is_dir():
        raise InputError(f"no bag at {p} (neither a folder nor an .mcap file)")
    meta = p / "metadata.yaml"
    if meta.is_file():
        import yaml

        try:
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            files = [p / f for f in info.get("relative_file_paths", [])]
        except (KeyError, TypeError, yaml.YAMLError) as exc:
            raise InputError(f"{meta} is not rosbag2 metadata: {exc}") from None
        if len(files) == 1 and files[0].is_file():
            return files[0]
    found = sorted(p.glob("*.mcap"))
    if len(found) != 1:
        raise InputError(f"bag folder {p} must hold exactly one .mcap file, found {[f.name for f in found]}")
    return found[0]


def read_bag(path: Path | str, topics: Iterable[str] | None = None) -> Bag:
    """Read every message (of ``topics``, default all) of the bag at ``path``; never fails on truncation.

    Raises:
        InputError: not an MCAP file (bad magic) or no bag there.
    """
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    f = mcap_file(path)
    wanted = None if topics is None else set(topics)
    bag_path = Path(path)
    schemas_by_id: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}
    infos: dict[str, TopicInfo] = {}
    metadata: dict[str, dict[str, str]] = {}
    messages: list[BagMessage] = []
    profile = library = ""
    footer = False
    truncation: str | None = None
    count = 0
    start: int | None = None
    end: int | None = None
    with open(f, "rb") as stream:
        reader = StreamReader(stream, validate_crcs=True)
        it = reader.records
        try:
            for rec in it:
                if isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    topic, type_name = ch
                    count += 1
                    infos[topic].count += 1
                    start = rec.log_time if start is None else min(start, rec.log_time)
                    end = rec.log_time if end is None else max(end, rec.log_time)
                    if wanted is None or topic in wanted:
                        messages.append(BagMessage(topic, type_name, rec.log_time, rec.publish_time,
                                                   rec.sequence, bytes(rec.data)))
                elif isinstance(rec, Channel):
                    if rec.id in channels:
                        continue
                    schema = schemas_by_id.get(rec.schema_id)
                    type_name = schema.name if schema is not None else ""
                    channels[rec.id] = (rec.topic, type_name)
                    if rec.topic not in infos:
                        infos[rec.topic] = TopicInfo(rec.topic, type_name, 0,
                                                     rec.metadata.get("offered_qos_profiles", ""),
                                                     rec.metadata.get("topic_type_hash", ""))
                elif isinstance(rec, Schema):
                    schemas_by_id.setdefault(rec.id, rec)
                elif isinstance(rec, Header):
                    profile, library = rec.profile, rec.library
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    footer = True
        except InvalidMagic as exc:
            if not schemas_by_id and not channels and not profile:
                raise InputError(f"{f} is not an MCAP file: {exc}") from None
            truncation = f"bad closing magic: {exc}"
        except (McapError, struct.error, ValueError, EOFError, OSError) as exc:
            truncation = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if truncation is None and not footer:
        truncation = "no data-end/footer records (the writer did not close the file)"
    if truncation is not None:
        truncation = f"{truncation}; read {count} messages up to the last complete chunk"
    schema_text = {s.name: s.data.decode("utf-8") for s in schemas_by_id.values()}
    info = BagInfo(bag_path, f, truncation is None, truncation, profile, library, infos, schema_text, metadata,
                   (bag_path / "metadata.yaml").is_file() if bag_path.is_dir() else False,
                   count, start, end, f.stat().st_size)
    return Bag(info, messages)


def make_decoder(schemas: dict[str, str], type_name: str) -> Callable[[bytes], Any]:
    """A CDR decoder for ``type_name`` from the bag's own ros2msg schema: ``rosbags`` parses the
    definition with its dependencies (``get_types_from_msg``) and deserializes (``deserialize_cdr``;
    arrays of numbers come out as numpy arrays).

    Raises:
        InputError: the bag has no schema for the type, or rosbags cannot parse it.
    """
    from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

    if type_name not in schemas:
        raise InputError(f"the bag has no schema for {type_name}")
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(get_types_from_msg(schemas[type_name], type_name))
    except TypesysError as exc:
        raise InputError(f"the bag's schema of {type_name} does not parse: {exc}") from None

    def decode(data: bytes) -> Any:
        return store.deserialize_cdr(data, type_name)

    return decode
