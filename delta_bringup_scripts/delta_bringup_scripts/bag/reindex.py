"""Make a bag whose writer died whole again (``delta bag reindex``, as ``ros2 bag reindex``). ROS-free.

A recorder killed with SIGKILL, or a machine that lost power, leaves an MCAP file without data-end
record, summary and footer, and no ``metadata.yaml``: ``rosbags`` refuses the folder and indexed
readers (Foxglove's ``McapIndexedReader``, ``mcap.reader.make_reader``) refuse the file. Every
complete chunk in it is still good. :func:`reindex` reads the file record by record with ``mcap``'s
``StreamReader`` (chunks decompressed and CRC-checked) and writes the same header, schemas,
channels, metadata records, attachments and messages -- same times, sequence numbers and bytes,
in file order, chunks compressed as the source's -- with ``mcap``'s ``Writer``, which adds the
chunk and message indexes, statistics, summary and footer; then a ``rosbag2`` metadata record and
``metadata.yaml`` as :class:`~delta_bringup_scripts.bag.writer.BagWriter` writes them on close.

Where the good part ends is found from the MCAP framing alone (each record is an opcode, a
64-bit length and that many bytes, :func:`scan`): the records that end inside the file are
complete, the one that does not (usually the chunk being filled when the writer died) is dropped,
and so is a complete chunk whose CRC does not match and everything after it. Those bytes are
reported; how many messages they held cannot be known (a cut chunk's count is in its index,
written after it).

In place (the default) the new file replaces the old one only once it is complete (written next
to it, then renamed); ``out`` writes a new bag folder instead and leaves the source untouched. A
file that is already complete is not rewritten in place (only ``metadata.yaml``). A bare ``.mcap``
file outside a bag folder (its folder not named after it, no ``metadata.yaml`` there) gets no
``metadata.yaml`` (the repaired file alone opens everywhere).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import yaml

from delta_bringup_scripts.bag.reader import mcap_file
from delta_bringup_scripts.bag.schema import message_type
from delta_bringup_scripts.bag.writer import _Topic, bag_metadata, dump_yaml, qos_yaml, write_metadata_yaml
from delta_description.errors import InputError

#: The 8 bytes an MCAP file starts and ends with.
MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_FOOTER_OPCODE = 0x02
#: What the rewrite adds to the source's library string (MCAP header).
LIBRARY_SUFFIX = "; reindexed by delta bag reindex (python mcap writer)"


@dataclass(frozen=True)
class Scan:
    """The MCAP framing of a file: where its last complete record ends, and whether it is closed."""

    size: int
    good_end: int
    closed: bool
    #: The record cut off at the end: its opcode name and declared length (``None``: none is).
    cut: tuple[str, int] | None = None

    @property
    def dropped(self) -> int:
        """Bytes after the last complete record (0 for a closed file)."""
        return 0 if self.closed else self.size - self.good_end


def _opcode_name(opcode: int) -> str:
    from mcap.opcode import Opcode

    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"record of opcode {opcode:#04x}"


def scan(path: Path) -> Scan:
    """Walk the records of the MCAP file at ``path`` by their lengths (no record is parsed).

    Raises:
        InputError: the file does not start with the MCAP magic.
    """
    size = path.stat().st_size
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise InputError(f"{path} is not an MCAP file: it does not start with the MCAP magic ({size} bytes)")
        pos = len(MAGIC)
        while pos + _RECORD_HEAD.size <= size:
            f.seek(pos)
            opcode, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
            end = pos + _RECORD_HEAD.size + length
            if end > size:
                return Scan(size, pos, False, (_opcode_name(opcode), _RECORD_HEAD.size + length))
            if opcode == _FOOTER_OPCODE:
                f.seek(end)
                closed = f.read(len(MAGIC)) == MAGIC
                return Scan(size, end + len(MAGIC) if closed else end, closed)
            pos = end
    return Scan(size, pos, False)


class _Prefix:
    """The first ``limit`` bytes of a binary file, read sequentially; ``pos`` = bytes handed out.
    Not an ``io.RawIOBase``: ``StreamReader`` then reads it directly (no buffer in between), so
    ``pos`` is where the record just parsed ends."""

    def __init__(self, f: BinaryIO, limit: int) -> None:
        self._f = f
        self._limit = limit
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        n = self._limit - self.pos if n < 0 else min(n, self._limit - self.pos)
        data = self._f.read(n) if n > 0 else b""
        self.pos += len(data)
        return data


@dataclass
class ReindexResult:
    """What :func:`reindex` found and wrote."""

    source: Path
    bag: Path
    mcap_path: Path
    was_complete: bool
    rewritten: bool
    messages: int
    topics: dict[str, int]
    chunks: int
    bytes_kept: int
    bytes_dropped: int
    reason: str | None
    skipped_messages: int = 0
    notes: list[str] = field(default_factory=list)
    #: The ``metadata.yaml`` written (``None``: a bare ``.mcap`` file outside a bag folder).
    metadata_yaml: Path | None = None

    def summary(self) -> str:
        """A few lines for the terminal."""
        if self.was_complete:
            head = f"{self.source}: already complete ({self.messages} messages on {len(self.topics)} topics)"
        else:
            lost = (f"dropped {self.bytes_dropped} bytes after offset {self.bytes_kept}" if self.bytes_dropped
                    else "nothing dropped")
            head = (f"{self.source}: recovered {self.messages} messages on {len(self.topics)} topics from "
                    f"{self.chunks} complete chunks; {lost} ({self.reason})")
        wrote = ([f"{self.mcap_path} (summary, indexes)"] if self.rewritten else []) + \
            ([str(self.metadata_yaml)] if self.metadata_yaml is not None else [])
        what = f"wrote {' and '.join(wrote)}" if wrote else "nothing to write"
        return "\n".join([head, *self.notes, what])


class _Copy:
    """Records of a source MCAP stream into an ``mcap.writer.Writer`` (ids renumbered by the writer)."""

    def __init__(self, writer: Any | None, extras: Sequence[ExtraTopic] = ()) -> None:
        self.writer = writer
        self.schemas: dict[int, tuple[int, str]] = {}
        self.channels: dict[int, _Topic] = {}
        self.topics: dict[str, _Topic] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.messages = self.skipped = self.chunks = self.added = 0
        self.start: int | None = None
        self.end: int | None = None
        # extra topics: keyed below 0 among the source's channel ids; (next index, topic, messages)
        self._extras: list[tuple[_Topic, Sequence[tuple[int, bytes, int]]]] = []
        self._next: list[int] = []
        for k, x in enumerate(extras):
            mt = message_type(x.type_name)
            sid = 0 if writer is None else writer.register_schema(mt.name, "ros2msg", mt.definition.encode("utf-8"))
            qos = [dict(q) for q in x.qos]
            cid = -1 - k if writer is None else writer.register_channel(
                x.topic, "cdr", sid, {"offered_qos_profiles": qos_yaml(qos), "topic_type_hash": mt.type_hash})
            t = _Topic(x.topic, mt.name, mt.type_hash, qos, cid)
            self.channels[-1 - k] = t
            self.topics.setdefault(x.topic, t)
            self._extras.append((t, x.messages))
            self._next.append(0)

    def _count(self, t: _Topic, log_time: int) -> None:
        t.count += 1
        self.messages += 1
        self.start = log_time if self.start is None else min(self.start, log_time)
        self.end = log_time if self.end is None else max(self.end, log_time)

    def flush_extras(self, until: int | None) -> None:
        """Write the extra messages logged at or before ``until`` (``None``: all that are left)."""
        for k, (t, msgs) in enumerate(self._extras):
            i = self._next[k]
            while i < len(msgs) and (until is None or msgs[i][0] <= until):
                log_time, data, pub = msgs[i]
                if self.writer is not None:
                    self.writer.add_message(t.channel_id, log_time, data, pub, t.count + 1)
                self._count(t, log_time)
                self.added += 1
                i += 1
            self._next[k] = i

    def record(self, rec: Any) -> None:
        from mcap.records import Attachment, Channel, Message, Metadata, Schema

        w = self.writer
        if isinstance(rec, Message):
            t = self.channels.get(rec.channel_id)
            if t is None:
                self.skipped += 1
                return
            if self._extras:
                self.flush_extras(rec.log_time)
            if w is not None:
                w.add_message(t.channel_id, rec.log_time, rec.data, rec.publish_time, rec.sequence)
            self._count(t, rec.log_time)
        elif isinstance(rec, Channel):
            if rec.id in self.channels:
                return
            schema_id, type_name = self.schemas.get(rec.schema_id, (0, ""))
            new_id = rec.id if w is None else w.register_channel(rec.topic, rec.message_encoding, schema_id,
                                                                 dict(rec.metadata))
            qos = yaml.safe_load(rec.metadata.get("offered_qos_profiles", "") or "[]") or []
            t = _Topic(rec.topic, type_name, rec.metadata.get("topic_type_hash", ""), list(qos), new_id)
            self.channels[rec.id] = t
            self.topics.setdefault(rec.topic, t)
        elif isinstance(rec, Schema):
            if rec.id not in self.schemas:
                new_id = rec.id if w is None else w.register_schema(rec.name, rec.encoding, rec.data)
                self.schemas[rec.id] = (new_id, rec.name)
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = dict(rec.metadata)
            if w is not None and rec.name != "rosbag2":  # regenerated for what the new file holds
                w.add_metadata(rec.name, dict(rec.metadata))
        elif isinstance(rec, Attachment) and w is not None:
            w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)

    def counts(self) -> dict[str, int]:
        """Messages per topic (over every channel of the topic)."""
        counts: dict[str, int] = {}
        for t in self.channels.values():
            counts[t.name] = counts.get(t.name, 0) + t.count
        return counts

    def bag_metadata(self, file_name: str) -> dict[str, Any]:
        counts = self.counts()
        return bag_metadata(file_name, [(t.name, t.type_name, t.type_hash, t.qos, counts[t.name])
                                        for t in self.topics.values()],
                            self.start, self.end, self.metadata.get("delta"))


def _records(path: Path, limit: int) -> Iterator[tuple[Any, int]]:
    """``(record, end offset)`` of every top-level record of the first ``limit`` bytes (chunks as
    :class:`mcap.records.Chunk`), from the header on; stops quietly at ``limit``."""
    from mcap.exceptions import EndOfFile
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        prefix = _Prefix(f, limit)
        records = StreamReader(prefix, emit_chunks=True, validate_crcs=True).records  # type: ignore[arg-type]
        try:
            for rec in records:
                yield rec, prefix.pos
        except EndOfFile:
            return


def _compression(name: str) -> Any:
    from mcap.writer import CompressionType

    kinds = {"": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
    if name not in kinds:
        raise InputError(f"chunk compression {name!r} is not one of {sorted(kinds)}")
    return kinds[name]


@dataclass(frozen=True)
class _Layout:
    """The source's MCAP header (``None`` if cut off), first chunk's compression, largest chunk (uncompressed)."""

    header: tuple[str, str] | None
    compression: str
    largest_chunk: int


def _layout(path: Path, limit: int) -> _Layout:
    """One pass over the records, chunks not decompressed."""
    from mcap.records import Chunk, Header

    header: tuple[str, str] | None = None
    compression = ""
    largest = 0
    for rec, _ in _records(path, limit):
        if isinstance(rec, Header):
            header = (rec.profile, rec.library)
        elif isinstance(rec, Chunk):
            if largest == 0:
                compression = rec.compression
            largest = max(largest, rec.uncompressed_size)
    return _Layout(header, compression, largest)


def _copy_records(path: Path, limit: int, copy: _Copy) -> tuple[int, str | None]:
    """Feed every record up to ``limit`` to ``copy``; returns where the good part ends and, if a chunk
    failed its check, why (then that chunk and everything after it are left out)."""
    from mcap.exceptions import McapError
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    good = len(MAGIC)
    for rec, end in _records(path, limit):
        if isinstance(rec, Chunk):
            try:
                inner = breakup_chunk(rec, validate_crc=True)
            except (McapError, ValueError, RuntimeError, struct.error, EOFError) as exc:
                return good, f"the chunk at offset {good} is damaged ({type(exc).__name__}: {exc})"
            copy.chunks += 1
            for r in inner:
                copy.record(r)
        else:
            copy.record(rec)
        good = end
    return good, None


def _target(source: Path, mcap_path: Path, out: Path | None) -> tuple[Path, Path, bool]:
    """The bag folder and MCAP file to write, and whether the folder gets a ``metadata.yaml`` (not
    for a bare ``.mcap`` file in a folder that is not its bag folder)."""
    if out is None:
        folder = source if source.is_dir() else mcap_path.parent
        if not source.is_dir() and mcap_path.name != f"{folder.name}_0.mcap" \
                and not (folder / "metadata.yaml").is_file():
            return folder, mcap_path, False
        others = [p for p in folder.glob("*.mcap") if p != mcap_path]
        if others:
            raise InputError(f"{folder} holds other MCAP files too ({[p.name for p in others]}): its metadata.yaml "
                             "cannot describe this one alone; use --out DIR")
        return folder, mcap_path, True
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"output bag folder {out} exists and is not empty")
    if out.resolve() == mcap_path.parent.resolve():
        raise InputError(f"output folder {out} is the source bag's folder; leave --out away to reindex in place")
    return out, out / f"{out.name}_0.mcap", True


@dataclass(frozen=True)
class ExtraTopic:
    """A topic to add while rewriting: ``messages`` are ``(log_time_ns, cdr, publish_time_ns)`` in
    log-time order, merged among the source's messages by log time."""

    topic: str
    type_name: str
    messages: Sequence[tuple[int, bytes, int]]
    qos: Sequence[Mapping[str, Any]] = ()


def _source(path: Path | str, out: Path | str | None) -> tuple[Path, Path, Path, Path, bool, Scan, _Layout]:
    """Source path, its MCAP file, the folder and file to write, whether a ``metadata.yaml`` goes
    with it, the scan and layout of the source.

    Raises:
        InputError: no bag, not MCAP, header cut off, or an output folder that cannot be used.
    """
    source = Path(path)
    src = mcap_file(source)
    folder, dest, with_yaml = _target(source, src, None if out is None else Path(out))
    sc = scan(src)
    layout = _layout(src, sc.good_end)
    if layout.header is None:
        raise InputError(f"{src} ends before its MCAP header is complete ({sc.size} bytes): nothing to recover")
    return source, src, folder, dest, with_yaml, sc, layout


def rewrite(path: Path | str, out: Path | str | None = None,
            extras: Sequence[ExtraTopic] = ()) -> ReindexResult:
    """Rewrite the bag at ``path`` from its complete records, with ``extras`` added (always writes a
    new file: in place, or the bag folder ``out``); see the module docstring.

    Raises:
        InputError: as :func:`reindex`.
    """
    from mcap.writer import Writer

    source, src, folder, dest, with_yaml, sc, layout = _source(path, out)
    profile, library = layout.header or ("", "")
    folder.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".reindex-tmp")
    try:
        with open(tmp, "wb") as f:
            # chunks as large as the source's largest (so about as many), 1 MiB if it had none
            writer = Writer(f, chunk_size=max(layout.largest_chunk, 1024) if layout.largest_chunk else 1 << 20,
                            compression=_compression(layout.compression))
            if LIBRARY_SUFFIX[2:] not in library:
                library = (library + LIBRARY_SUFFIX) if library else LIBRARY_SUFFIX[2:]
            writer.start(profile=profile, library=library)
            copy = _Copy(writer, extras)
            good, damaged = _copy_records(src, sc.good_end, copy)
            copy.flush_extras(None)
            dropped = 0 if sc.closed and damaged is None else sc.size - good
            if sc.closed and damaged is None:
                reason = None
            elif damaged is not None:
                reason = damaged
            elif sc.cut is None:
                reason = "the file ends after a complete record, without summary and footer"
            else:
                reason = f"the {sc.cut[0]} there is cut off: {dropped} of its {sc.cut[1]} bytes are in the file"
            info = copy.bag_metadata(dest.name)
            if reason is not None:
                writer.add_metadata("delta_reindex", {
                    "messages_recovered": str(copy.messages - copy.added), "bytes_dropped": str(dropped),
                    "source_size": str(sc.size), "reason": reason})
            writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(info).strip()})
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)
    meta = write_metadata_yaml(folder, info) if with_yaml else None
    notes = [f"{copy.skipped} messages of channels never declared were left out"] if copy.skipped else []
    return ReindexResult(source, folder, dest, sc.closed and reason is None, True, copy.messages - copy.added,
                         copy.counts(), copy.chunks, good, dropped, reason, copy.skipped, notes, meta)


def reindex(path: Path | str, out: Path | str | None = None) -> ReindexResult:
    """Rewrite the summary, indexes and ``metadata.yaml`` of the bag at ``path`` from its complete chunks.

    Args:
        path: a bag folder (its one ``.mcap`` file) or an ``.mcap`` file.
        out: a new bag folder to write (must not exist or be empty); default: in place.

    Raises:
        InputError: no bag there, not an MCAP file, or the MCAP header itself is cut off.
    """
    source, src, folder, dest, with_yaml, sc, _ = _source(path, out)
    if sc.closed and out is None:  # nothing to repair in the file: metadata.yaml from what it holds
        copy = _Copy(None)
        _copy_records(src, sc.good_end, copy)
        meta = write_metadata_yaml(folder, copy.bag_metadata(dest.name)) if with_yaml else None
        return ReindexResult(source, folder, dest, True, False, copy.messages, copy.counts(), copy.chunks,
                             sc.size, 0, None, copy.skipped, [], meta)
    return rewrite(path, out)
