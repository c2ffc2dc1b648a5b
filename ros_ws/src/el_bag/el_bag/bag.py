"""A rosbag2 (Jazzy, metadata version 9) bag directory of MCAP files, written with the mcap
library; no rclpy here, so it is tested and reused without a ROS graph.

Layout of ``DIR/``:

- ``<name>_0.mcap``: profile ``ros2``; one schema per message type (encoding ``ros2msg``, data the
  full definition of :mod:`el_bag.definitions`); one channel per topic (message encoding
  ``cdr``, metadata ``offered_qos_profiles`` as a YAML string and ``topic_type_hash``); zstd
  chunks, closed at least every ``flush_period_ns`` so that a killed recorder loses at most the
  open chunk; on :meth:`BagWriter.close` the summary, the index and a ``rosbag2`` metadata
  record (``serialized_metadata``, ``ROS_DISTRO``) as rosbag2's MCAP plugin writes them;
- ``metadata.yaml``: ``rosbag2_bagfile_information`` as ``ros2 bag info`` reads it.

A recorder started again in the same directory (``continue_split``) first completes every file
an earlier recorder left unfinished (a SIGKILL leaves no summary: it is rewritten in place from
its complete chunks, its metadata records kept), then writes the next file, ``<name>_1.mcap``
and so on, like a split bag of rosbag2; metadata.yaml lists every file and states, in
``custom_data["el.gaps"]`` (JSON), the wall-time interval between one file's last message and the
next one's first, in which nothing was recorded.

With ``max_file_bytes`` a file that reaches that size is closed complete and the next begun, as
rosbag2 splits at ``max_bagfile_size``: each file is readable on its own (its own schemas,
channels, metadata records and summary), and its own metadata record says ``el.closed_at_size``,
so no gap is stated after it.
"""
from __future__ import annotations

import collections
import errno
import functools
import hashlib
import itertools
import json
import re
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from el_bag.definitions import full_definition, type_hash

ROSBAG2_VERSION = 9
ROS_DISTRO = "jazzy"
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as rosbag2 writes it
# Types whose serialized form begins with a builtin_interfaces/Time (a Header's stamp or the
# time itself): their publish_time is that stamp, the sample time.
STAMPED_TYPES = frozenset({"sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray",
                           "std_msgs/msg/Header", "rosgraph_msgs/msg/Clock", "rcl_interfaces/msg/Log"})
_STAMP = struct.Struct("<iI")


class BagError(OSError):
    """The bag cannot be created or written (unwritable directory, full disk)."""


def leading_stamp_ns(data: bytes) -> int | None:
    """The Time at the start of a CDR payload [ns], or None if the bytes are too short."""
    if len(data) < 12:
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def qos_dict(reliability: str, durability: str, history: str = "keep_last", depth: int = 0,
             deadline_ns: int | None = None, lifespan_ns: int | None = None, liveliness: str = "automatic",
             lease_ns: int | None = None) -> dict:
    """One offered QoS profile in rosbag2's version-9 form."""
    def dur(ns):
        if ns is None or ns <= 0 or ns >= 9223372036854775807:
            return dict(INFINITE)
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": dur(deadline_ns), "lifespan": dur(lifespan_ns), "liveliness": liveliness,
            "liveliness_lease_duration": dur(lease_ns), "avoid_ros_namespace_conventions": False}


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list
    type_hash: str
    stamped: bool
    count: int = 0
    last_stamp: int = -1   # the latest header stamp written [ns] (stamped types)


@dataclass
class _Part:
    """A file of the bag written by an earlier recorder."""

    name: str
    first_ns: int | None
    last_ns: int | None
    topics: dict          # topic -> _Topic (count of this file)
    repaired: str | None = None   # why it had to be completed, if it had to
    closed_at_size: bool = False     # closed because it reached max_file_bytes: no gap after it
    last_stamp_ns: dict = field(default_factory=dict)   # topic of a stamped type -> its latest stamp [ns]
    metadata_names: frozenset = frozenset()   # the names of its metadata records

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


class RecentMessages:
    """Whether a message is one of the last ``depth`` of its topic, byte for byte: a node that
    restarts sends its last messages once more, and a recorder that restarts gets its writers'
    histories; neither is a new message. Each message is remembered by a 128-bit BLAKE2b digest,
    so memory is bounded by ``depth`` digests per topic (about 100 bytes each), whatever the
    messages' size: ``depth`` must cover the deepest writer history a restart sends again."""

    def __init__(self, depth: int = 256) -> None:
        self.depth = depth
        self._by_topic: dict[str, tuple[set, collections.deque]] = {}

    def seen(self, topic: str, data: bytes) -> bool:
        """True for a repeat; otherwise remembers ``data`` and returns False."""
        entry = self._by_topic.get(topic)
        if entry is None:
            entry = self._by_topic[topic] = (set(), collections.deque())
        held, order = entry
        digest = hashlib.blake2b(data, digest_size=16).digest()
        if digest in held:
            return True
        held.add(digest)
        order.append(digest)
        if len(order) > self.depth:
            held.discard(order.popleft())
        return False


BAG_METADATA = "metadata.yaml"            # a rosbag2 bag directory's description of its files
CLOSED_AT_SIZE = "el.closed_at_size"   # custom_data of the metadata record of a file split at its size
SCENARIO_RECORD = "el_scenario"        # metadata record of the scenario a bag was recorded from (path, yaml, ...)
LAST_STAMPS = "el.last_stamps"         # metadata record of a file: per stamped topic, its latest stamp [ns]


def _closed_at_size(metadata: dict) -> bool:
    """Whether a file's own rosbag2 metadata record says it was closed at the size limit."""
    try:
        info = yaml.safe_load(metadata.get("rosbag2", {}).get("serialized_metadata", "")) or {}
        return (info.get("custom_data") or {}).get(CLOSED_AT_SIZE) == "true"
    except (yaml.YAMLError, AttributeError):
        return False


def _finished(path: Path) -> bool:
    """Whether an MCAP file was closed by its writer: a summary and a rosbag2 metadata record."""
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            return reader.get_summary() is not None and any(m.name == "rosbag2" for m in reader.iter_metadata())
    except Exception:  # a file cut short or damaged is not finished, whatever the reader says
        return False


def _part_files(directory: Path, name: str) -> list[Path]:
    pattern = re.compile(rf"{re.escape(name)}_(\d+)\.mcap")
    found = [(int(m.group(1)), p) for p in directory.glob(f"{name}_*.mcap") if (m := pattern.fullmatch(p.name))]
    return [p for _, p in sorted(found)]


@dataclass
class BagWriter:
    """Writes one bag directory; :meth:`close` makes it complete (summary, index, metadata.yaml).

    ``continue_split``: the directory may hold the files of an earlier recorder of this run;
    complete them and write the next file (see the module's text). ``recent`` (with
    ``continue_split``) is filled with the last messages of each topic found there.
    """

    directory: Path
    flush_period_ns: int = 500_000_000
    compression: str = "zstd"
    name: str = "bag"
    topics: dict = field(default_factory=dict)
    continue_split: bool = False
    recent: RecentMessages | None = None
    max_file_bytes: int = 0   # > 0: a file that reaches this size is closed and the next begun

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        self.parts: list[_Part] = []
        self._metadata_records: list[tuple[str, dict]] = []
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            if self.continue_split:
                # Only the last two files are read whole: the writers' histories are repeats of
                # their tails (``recent``), and a long run's earlier files are known by their
                # summaries alone (a recorder started again must not read gigabytes).
                files = _part_files(self.directory, self.name)
                self.parts = [(i < len(files) - 2 and self._summarized(p)) or self._complete(p)
                              for i, p in enumerate(files)]
        except OSError as exc:
            raise BagError(f"cannot create the bag in {self.directory}: {exc}") from exc
        self.closed = False
        self._open_next()

    def _open_next(self) -> None:
        """Begin the next file of the bag, ``<name>_<number of files before>.mcap``."""
        self.path = self.directory / f"{self.name}_{len(self.parts)}.mcap"
        try:
            self._stream = open(self.path, "wb")  # noqa: SIM115 - the writer holds it until close()
        except OSError as exc:
            raise BagError(f"cannot create the bag in {self.directory}: {exc}") from exc
        comp = CompressionType.ZSTD if self.compression == "zstd" else CompressionType.NONE
        self._writer = Writer(self._stream, compression=comp, chunk_size=4 * 1024 * 1024)
        self._schemas: dict[str, int] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._last_flush_ns: int | None = None
        self._split_due = False
        self._guard(lambda: self._writer.start(profile="ros2", library="el_recorder"))

    def _summarized(self, path: Path) -> _Part | None:
        """A complete earlier file, known from its summary and metadata records alone; None for a
        file without them (its recorder died, or another writer made it): read it whole."""
        try:
            with open(path, "rb") as fh:
                reader = make_reader(fh)
                summary = reader.get_summary()
                metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        except Exception:  # anything unreadable is read whole, and repaired, instead
            return None
        if summary is None or summary.statistics is None or "rosbag2" not in metadata or LAST_STAMPS not in metadata:
            return None
        counts = summary.statistics.channel_message_counts
        topics = {}
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            if schema is not None:
                qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "[]")) or []
                topics[ch.topic] = _Topic(ch.topic, schema.name, ch.id, qos, ch.metadata.get("topic_type_hash", ""),
                                          schema.name in STAMPED_TYPES, counts.get(ch.id, 0))
        st = summary.statistics
        try:
            stamps = {name: int(v) for name, v in metadata[LAST_STAMPS].items()}
        except ValueError:
            return None
        return _Part(path.name, st.message_start_time if st.message_count else None,
                     st.message_end_time if st.message_count else None, topics, None, _closed_at_size(metadata), stamps,
                     frozenset(metadata))

    def _complete(self, path: Path) -> _Part:
        """An earlier file of this bag, read as a stream: its counts, the latest stamp and the last
        messages of each topic (``recent``); rewritten complete in place, as it is read, if its
        recorder died before finishing it. Memory: a chunk and ``recent``'s depth per topic."""
        tmp = self.directory / f".{path.stem}.repair"
        out = None
        if not _finished(path):
            shutil.rmtree(tmp, ignore_errors=True)
            out = BagWriter(tmp, compression=self.compression, name=self.name)
        depth = self.recent.depth if self.recent is not None else 0
        schemas: dict[int, Schema] = {}
        topics: dict[int, _Topic] = {}
        tails: dict[int, collections.deque] = {}
        metadata: dict[str, dict] = {}
        stamps: dict[str, int] = {}
        first: int | None = None
        last: int | None = None
        records = ReadableRecords(path)
        for rec in records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel) and rec.schema_id in schemas and rec.id not in topics:
                name = schemas[rec.schema_id].name
                qos = yaml.safe_load(rec.metadata.get("offered_qos_profiles", "[]")) or []
                t = topics[rec.id] = _Topic(rec.topic, name, rec.id, qos,
                                            rec.metadata.get("topic_type_hash", ""), name in STAMPED_TYPES)
                if out is not None:
                    out.add_topic(t.name, t.type, t.qos)
            elif isinstance(rec, Message) and rec.channel_id in topics:
                t = topics[rec.channel_id]
                t.count += 1
                first = rec.log_time if first is None else min(first, rec.log_time)
                last = rec.log_time if last is None else max(last, rec.log_time)
                if t.stamped and rec.publish_time > stamps.get(t.name, -1):
                    stamps[t.name] = rec.publish_time
                if depth:
                    tails.setdefault(rec.channel_id, collections.deque(maxlen=depth)).append(rec.data)
                if out is not None:
                    out.write(t.name, rec.data, rec.log_time)
            elif isinstance(rec, Metadata):
                metadata[rec.name] = rec.metadata
                if out is not None and rec.name not in ("rosbag2", LAST_STAMPS):
                    out.add_metadata(rec.name, rec.metadata)
        if self.recent is not None:
            # The last messages of each topic, in order: what the writers' histories send again.
            for cid, kept in tails.items():
                for data in kept:
                    self.recent.seen(topics[cid].name, data)
        repaired = None
        if out is not None:
            repaired = records.problem or f"{path.name} has no summary (its recorder did not close it)"
            out.close()
            (tmp / f"{self.name}_0.mcap").replace(path)
            shutil.rmtree(tmp, ignore_errors=True)
        return _Part(path.name, first, last, {t.name: t for t in topics.values()}, repaired,
                     _closed_at_size(metadata), stamps, frozenset(metadata))

    def has_metadata(self, name: str) -> bool:
        """Whether an earlier file of the bag holds a metadata record ``name``."""
        return any(name in part.metadata_names for part in self.parts)

    def last_stamps(self) -> dict[str, int]:
        """Per topic of a stamped type, the latest header stamp the earlier files hold [ns]."""
        out: dict[str, int] = {}
        for part in self.parts:
            for topic, stamp in part.last_stamp_ns.items():
                out[topic] = max(out.get(topic, -1), stamp)
        return out

    def recorded(self) -> dict[str, int]:
        """Messages per topic in the whole bag, the earlier files' included."""
        counts: dict[str, int] = {}
        for topics in [p.topics for p in self.parts] + [self.topics]:
            for t in topics.values():
                counts[t.name] = counts.get(t.name, 0) + t.count
        return counts

    def _guard(self, action):
        try:
            return action()
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise BagError(f"the disk of {self.directory} is full: {self.path} keeps the "
                               f"{self.message_count} messages written before, up to the last complete chunk; "
                               f"'scripts/el recover' rebuilds a bag of them once there is room") from exc
            raise BagError(f"writing {self.path} failed: {exc}") from exc

    def add_metadata(self, name: str, data: dict) -> None:
        """A named MCAP metadata record (string keys and values), e.g. the run's scenario; every
        later file of a bag split at its size has it too."""
        record = {str(k): str(v) for k, v in data.items()}
        self._metadata_records.append((name, record))
        self._guard(lambda: self._writer.add_metadata(name, record))
        self._guard(self._stream.flush)

    def add_topic(self, name: str, type_name: str, offered_qos: list) -> None:
        """Register a topic (once); ``offered_qos`` is a list of :func:`qos_dict` profiles."""
        if name in self.topics:
            return
        for part in self.parts:
            if name in part.topics:
                # As the earlier file has it: one topic, one description, in every file of the bag
                # (a reader of the whole bag, such as rosbags, matches the files' channels by it).
                offered_qos = part.topics[name].qos
                break
        if type_name not in self._schemas:
            text = full_definition(type_name)
            # Schema names are 'pkg/msg/Type', as rosbag2 writes them.
            self._schemas[type_name] = self._guard(
                lambda: self._writer.register_schema(type_name, "ros2msg", text.encode("utf-8")))
        thash = type_hash(type_name)
        meta = {"offered_qos_profiles": yaml.safe_dump(offered_qos, sort_keys=False).rstrip("\n"),
                "topic_type_hash": thash}
        cid = self._guard(lambda: self._writer.register_channel(name, "cdr", self._schemas[type_name], meta))
        self.topics[name] = _Topic(name, type_name, cid, offered_qos, thash, type_name in STAMPED_TYPES)

    def write(self, topic: str, data: bytes, log_time_ns: int) -> int | None:
        """Append one serialized message received at ``log_time_ns`` (wall clock); returns the
        header stamp it was written with as publish_time [ns], None for a type without one."""
        if self._split_due:
            self._split()
        t = self.topics[topic]
        publish = leading_stamp_ns(data) if t.stamped else None
        self._guard(lambda: self._writer.add_message(t.channel_id, log_time_ns, data,
                                                     publish if publish is not None else log_time_ns, t.count))
        t.count += 1
        if publish is not None and publish > t.last_stamp:
            t.last_stamp = publish
        if self._first_ns is None:
            self._first_ns = self._last_ns = self._last_flush_ns = log_time_ns
        elif log_time_ns < self._first_ns:
            self._first_ns = log_time_ns
        elif self._last_ns is None or log_time_ns > self._last_ns:
            self._last_ns = log_time_ns
        return publish

    def flush_if_due(self, now_ns: int) -> bool:
        """Close the open chunk and hand it to the OS if the last flush is older than the period."""
        if self._last_flush_ns is None or now_ns - self._last_flush_ns < self.flush_period_ns:
            return False
        self.flush(now_ns)
        return True

    def flush(self, now_ns: int | None = None) -> None:
        self._guard(self._writer.flush)
        self._last_flush_ns = now_ns if now_ns is not None else self._last_flush_ns
        # The next file begins with the next message: a bag never ends in an empty file.
        self._split_due = bool(self.max_file_bytes) and self._guard(self._stream.tell) >= self.max_file_bytes

    def _split(self) -> None:
        """Close the current file, complete (summary, index, metadata record), and go on in the
        next: as rosbag2 splits at ``max_bagfile_size``, each file readable on its own."""
        self._finish_file(closed_at_size=True)
        self.parts.append(_Part(self.path.name, self._first_ns, self._last_ns, self.topics, None, True))
        old_topics, self.topics = self.topics, {}
        self._open_next()
        for name, record in self._metadata_records:
            self._guard(functools.partial(self._writer.add_metadata, name, record))
        for t in old_topics.values():
            self.add_topic(t.name, t.type, t.qos)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def metadata(self) -> dict:
        """``rosbag2_bagfile_information`` of what has been written so far."""
        files = [(p.name, p.first_ns, p.last_ns, p.message_count) for p in self.parts]
        files.append((self.path.name, self._first_ns, self._last_ns, self.message_count))
        firsts = [f[1] for f in files if f[1] is not None]
        lasts = [f[2] for f in files if f[2] is not None]
        start = min(firsts) if firsts else 0
        duration = (max(lasts) - start) if firsts else 0
        merged: dict[str, _Topic] = {}
        for topics in [p.topics for p in self.parts] + [self.topics]:
            for t in topics.values():
                m = merged.setdefault(t.name, _Topic(t.name, t.type, 0, t.qos, t.type_hash, t.stamped))
                m.count += t.count
        # A file closed at its size is followed at once by the next: no gap after it.
        at_size = {p.name for p in self.parts if p.closed_at_size}
        gaps = [{"after": a[0], "before": b[0], "from_ns": a[2], "to_ns": b[1],
                 "seconds": (b[1] - a[2]) / 1e9 if a[2] is not None and b[1] is not None else None}
                for a, b in itertools.pairwise(files) if a[0] not in at_size]
        custom = {"el.gaps": json.dumps(gaps)} if gaps else {}
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f[3] for f in files),
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in merged.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f[0] for f in files],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": first or 0},
                       "duration": {"nanoseconds": (last - first) if first is not None and last is not None else 0},
                       "message_count": count}
                      for name, first, last, count in files],
            "custom_data": custom,
            "ros_distro": ROS_DISTRO,
        }

    def _finish_file(self, closed_at_size: bool = False) -> dict:
        """The current file's rosbag2 metadata record, summary and index; the bag's metadata."""
        info = self.metadata()
        if closed_at_size:
            info["custom_data"] = {**info["custom_data"], CLOSED_AT_SIZE: "true"}
        self._guard(lambda: self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(info, sort_keys=False), "ROS_DISTRO": ROS_DISTRO}))
        stamps = {t.name: str(t.last_stamp) for t in self.topics.values() if t.last_stamp >= 0}
        self._guard(lambda: self._writer.add_metadata(LAST_STAMPS, stamps))
        self._guard(self._writer.finish)
        self._guard(self._stream.close)
        return info

    def close(self) -> None:
        """Write the summary and index, the rosbag2 metadata record, and metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        info = self._finish_file()
        tmp = self.directory / "metadata.yaml.tmp"
        self._guard(lambda: tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)))
        self._guard(lambda: tmp.replace(self.directory / BAG_METADATA))


class ReadableRecords:
    """The records of the MCAP file ``path`` in file order, as far as a reader gets, even in an
    unfinished file; once iterated, ``problem`` says where and why reading stopped early (None
    for a complete file). Read as a stream: a chunk in memory at a time."""

    def __init__(self, path: Path) -> None:
        self.path, self.problem, self.messages = Path(path), None, 0

    def __iter__(self):
        with open(self.path, "rb") as fh:
            try:
                for rec in StreamReader(fh, validate_crcs=True).records:
                    if isinstance(rec, Message):
                        self.messages += 1
                    yield rec
            except Exception as exc:  # any damage ends the readable part; say which
                self.problem = (f"{self.path.name} ends early or is damaged after {self.messages} messages "
                                f"({type(exc).__name__}: {exc})")


def read_readable(path: Path):
    """Every record of :class:`ReadableRecords`, gathered: ``(schemas, channels, messages,
    metadata by name, problem)``."""
    schemas, channels, messages, metadata = {}, {}, [], {}
    records = ReadableRecords(path)
    for rec in records:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            messages.append(rec)
        elif isinstance(rec, Metadata):
            metadata[rec.name] = rec.metadata
    return schemas, channels, messages, metadata, records.problem


def recover(src: Path, dst_dir: Path) -> dict:
    """Rebuild a complete bag in ``dst_dir`` from what can be read of an unfinished MCAP ``src``
    (a recorder killed with SIGKILL): every complete chunk's schemas, channels and messages.

    Refuses (:class:`BagError`) when the disk of ``dst_dir`` has less room than ``src`` takes;
    writes into ``dst_dir``.partial and renames it at the end, so that a failure leaves nothing
    that blocks a retry. Returns ``{"messages": n, "per_topic": {...}, "problem": text or None}``.
    """
    src, dst_dir = Path(src), Path(dst_dir)
    need = 2 * src.stat().st_size + 1024 * 1024
    free = shutil.disk_usage(dst_dir.parent).free
    if free < need:
        raise BagError(f"the disk of {dst_dir.parent} has {free // 1024} KiB free; recovering {src} needs about "
                       f"{need // 1024} KiB: make room and run it again")
    partial = dst_dir.with_name(dst_dir.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    schemas, channels, messages, _, problem = read_readable(src)
    name = src.stem.rsplit("_", 1)[0] + "_recovered"
    try:
        out = BagWriter(partial, name=name)
        for ch in channels.values():
            schema = schemas.get(ch.schema_id)
            if schema is None:
                continue
            qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "[]")) or []
            out.add_topic(ch.topic, schema.name, qos)
        for m in sorted(messages, key=lambda m: m.log_time):
            ch = channels.get(m.channel_id)
            if ch is not None and ch.topic in out.topics:
                out.write(ch.topic, m.data, m.log_time)
        out.close()
        partial.replace(dst_dir)
    except OSError:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return {"messages": out.message_count, "per_topic": {t.name: t.count for t in out.topics.values()},
            "problem": problem}
