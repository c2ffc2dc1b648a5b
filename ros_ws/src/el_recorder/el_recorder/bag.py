"""A rosbag2 (Jazzy, metadata version 9) bag directory with one MCAP file, written with the mcap
library; no rclpy here, so it is tested and reused without a ROS graph.

Layout of ``DIR/``:

- ``<name>_0.mcap``: profile ``ros2``; one schema per message type (encoding ``ros2msg``, data the
  full definition of :mod:`el_recorder.definitions`); one channel per topic (message encoding
  ``cdr``, metadata ``offered_qos_profiles`` as a YAML string and ``topic_type_hash``); zstd
  chunks, closed at least every ``flush_period_ns`` so that a killed recorder loses at most the
  open chunk; on :meth:`BagWriter.close` the summary, the index and a ``rosbag2`` metadata
  record (``serialized_metadata``, ``ROS_DISTRO``) as rosbag2's MCAP plugin writes them;
- ``metadata.yaml``: ``rosbag2_bagfile_information`` as ``ros2 bag info`` reads it.
"""
from __future__ import annotations

import errno
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from el_recorder.definitions import full_definition, type_hash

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


def leading_stamp_ns(data: bytes) -> Optional[int]:
    """The Time at the start of a CDR payload [ns], or None if the bytes are too short."""
    if len(data) < 12:
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def qos_dict(reliability: str, durability: str, history: str = "keep_last", depth: int = 0,
             deadline_ns: Optional[int] = None, lifespan_ns: Optional[int] = None, liveliness: str = "automatic",
             lease_ns: Optional[int] = None) -> dict:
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


@dataclass
class BagWriter:
    """Writes one bag directory; :meth:`close` makes it complete (summary, index, metadata.yaml)."""

    directory: Path
    flush_period_ns: int = 500_000_000
    compression: str = "zstd"
    name: str = "bag"
    topics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self.path = self.directory / f"{self.name}_0.mcap"
            self._stream = open(self.path, "wb")
        except OSError as exc:
            raise BagError(f"cannot create the bag in {self.directory}: {exc}") from exc
        comp = CompressionType.ZSTD if self.compression == "zstd" else CompressionType.NONE
        self._writer = Writer(self._stream, compression=comp, chunk_size=4 * 1024 * 1024)
        self._schemas: dict[str, int] = {}
        self._first_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._last_flush_ns: Optional[int] = None
        self.closed = False
        self._guard(lambda: self._writer.start(profile="ros2", library="el_recorder"))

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
        """A named MCAP metadata record (string keys and values), e.g. the run's scenario."""
        self._guard(lambda: self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()}))
        self._guard(self._stream.flush)

    def add_topic(self, name: str, type_name: str, offered_qos: list) -> None:
        """Register a topic (once); ``offered_qos`` is a list of :func:`qos_dict` profiles."""
        if name in self.topics:
            return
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

    def write(self, topic: str, data: bytes, log_time_ns: int) -> Optional[int]:
        """Append one serialized message received at ``log_time_ns`` (wall clock); returns the
        header stamp it was written with as publish_time [ns], None for a type without one."""
        t = self.topics[topic]
        publish = leading_stamp_ns(data) if t.stamped else None
        self._guard(lambda: self._writer.add_message(t.channel_id, log_time_ns, data,
                                                     publish if publish is not None else log_time_ns, t.count))
        t.count += 1
        if self._first_ns is None:
            self._first_ns = self._last_ns = self._last_flush_ns = log_time_ns
        elif log_time_ns < self._first_ns:
            self._first_ns = log_time_ns
        elif log_time_ns > self._last_ns:
            self._last_ns = log_time_ns
        return publish

    def flush_if_due(self, now_ns: int) -> bool:
        """Close the open chunk and hand it to the OS if the last flush is older than the period."""
        if self._last_flush_ns is None or now_ns - self._last_flush_ns < self.flush_period_ns:
            return False
        self.flush(now_ns)
        return True

    def flush(self, now_ns: Optional[int] = None) -> None:
        self._guard(self._writer.flush)
        self._last_flush_ns = now_ns if now_ns is not None else self._last_flush_ns

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def metadata(self) -> dict:
        """``rosbag2_bagfile_information`` of what has been written so far."""
        start = self._first_ns or 0
        duration = (self._last_ns - self._first_ns) if self._first_ns is not None else 0
        rel = self.path.name
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self.topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [rel],
            "files": [{"path": rel, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": self.message_count}],
            "custom_data": {},
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Write the summary and index, the rosbag2 metadata record, and metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        info = self.metadata()
        self._guard(lambda: self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(info, sort_keys=False), "ROS_DISTRO": ROS_DISTRO}))
        self._guard(self._writer.finish)
        self._guard(self._stream.close)
        tmp = self.directory / "metadata.yaml.tmp"
        self._guard(lambda: tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)))
        self._guard(lambda: tmp.replace(self.directory / "metadata.yaml"))


def read_readable(path: Path):
    """Every record an MCAP reader gets out of ``path`` in file order, even an unfinished file:
    ``(schemas, channels, messages, metadata by name, problem)``, where ``problem`` says where
    and why reading stopped early (None for a complete file)."""
    schemas, channels, messages, metadata = {}, {}, [], {}
    problem = None
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = rec.metadata
        except Exception as exc:  # noqa: BLE001 - any damage ends the readable part; say which
            problem = (f"{Path(path).name} ends early or is damaged after {len(messages)} messages "
                       f"({type(exc).__name__}: {exc})")
    return schemas, channels, messages, metadata, problem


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
