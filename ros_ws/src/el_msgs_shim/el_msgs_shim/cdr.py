"""sensor_msgs/JointState as serialized CDR bytes, without building Python message objects.

Why: in a lockstep run every step costs about a dozen publishes and thirty deliveries, and
rclpy's conversion of a JointState between Python objects and C structs (about 8 us to build and
17 us to take one, measured on the project machine) was a fixed part of each. Agents and the
leader therefore publish the bytes this module packs and take raw bytes from their
subscriptions. The layout is the OMG XCDR1 little-endian encoding that rmw_fastrtps writes (the
4-byte encapsulation header 00 01 00 00, then every primitive aligned to its size counted from
the end of that header); tests check it against ``rclpy.serialization`` both ways.

Decoding validates the whole buffer: a truncated or oversized buffer, a string without its
terminating NUL, a count that runs past the end, or a big-endian payload raise
:class:`MessageError` with what is wrong; nothing half-decoded is returned.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from el_msgs_shim.errors import MessageError

_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
MAX_ARRAY = 1 << 16  # far beyond any arm; bounds the work a hostile count can ask for


def _pad(n: int, align: int) -> int:
    return (-n) % align


def _pack_string(out: bytearray, text: str) -> None:
    data = text.encode("utf-8") + b"\x00"
    out += b"\x00" * _pad(len(out) - 4, 4)
    out += _U32.pack(len(data))
    out += data


def _pack_doubles(out: bytearray, values: Sequence[float]) -> None:
    out += b"\x00" * _pad(len(out) - 4, 4)
    out += _U32.pack(len(values))
    if values:
        out += b"\x00" * _pad(len(out) - 4, 8)
        out += struct.pack(f"<{len(values)}d", *values)


def pack_joint_state(sec: int, nanosec: int, frame_id: str, names: Sequence[str], position: Sequence[float],
                     velocity: Sequence[float], effort: Sequence[float]) -> bytes:
    """Serialized sensor_msgs/JointState (CDR little-endian, with encapsulation header)."""
    out = bytearray(_CDR_LE)
    out += _STAMP.pack(sec, nanosec)
    _pack_string(out, frame_id)
    out += b"\x00" * _pad(len(out) - 4, 4)
    out += _U32.pack(len(names))
    for name in names:
        _pack_string(out, name)
    for values in (position, velocity, effort):
        _pack_doubles(out, values)
    return bytes(out)


class _Reader:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes) -> None:
        self.buf, self.pos = buf, 4

    def _need(self, n: int, what: str) -> None:
        if self.pos + n > len(self.buf):
            raise MessageError(f"JointState bytes end inside {what} (offset {self.pos}, {len(self.buf)} bytes)")

    def align(self, a: int) -> None:
        self.pos += _pad(self.pos - 4, a)

    def u32(self, what: str) -> int:
        self.align(4)
        self._need(4, what)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def string(self, what: str) -> str:
        n = self.u32(what)
        if n == 0:
            raise MessageError(f"{what}: a CDR string has length 0 (no NUL)")
        self._need(n, what)
        raw = self.buf[self.pos:self.pos + n]
        self.pos += n
        if raw[-1] != 0:
            raise MessageError(f"{what}: string is not NUL-terminated")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MessageError(f"{what}: not UTF-8") from exc

    def doubles(self, what: str) -> tuple[float, ...]:
        n = self.u32(what)
        if n > MAX_ARRAY:
            raise MessageError(f"{what}: {n} entries")
        if n == 0:
            return ()
        self.align(8)
        self._need(8 * n, what)
        vals = struct.unpack_from(f"<{n}d", self.buf, self.pos)
        self.pos += 8 * n
        return vals


class JointStateLayout:
    """The exact bytes of a JointState of one sender and shape, for a fast path on receive.

    Everything but the stamp and the values is fixed for a given sender (frame_id, joint names,
    array lengths), so a buffer of the expected length whose fixed bytes match is read with one
    ``struct`` call. Any other buffer (another publisher's padding bytes, another shape, a
    malformed one) goes through :func:`unpack_joint_state`, which validates it field by field.
    """

    def __init__(self, frame_id: str, names: Sequence[str], lengths: tuple[int, int, int], tag_digits: int = 0) -> None:
        template = pack_joint_state(0, 0, frame_id, names, *([0.0] * n for n in lengths))
        self.size = len(template)
        self.frame_id, self.names = frame_id, tuple(names)
        self.lengths = lengths
        # The variable parts, in order: the authentication tag (the last ``tag_digits`` characters
        # of frame_id, el_msgs_shim.auth) and the doubles of each non-empty array; everything in
        # between is fixed.
        r = _Reader(template)
        r.pos = 12
        r.string("frame_id")
        slots: list[tuple[int, str, int]] = []     # (offset, struct code, bytes)
        if tag_digits:
            slots.append((r.pos - 1 - tag_digits, f"{tag_digits}s", tag_digits))
        for _ in range(r.u32("name")):
            r.string("name")
        for n in lengths:
            r.u32("count")
            if n:
                r.align(8)
                slots.append((r.pos, f"{n}d", 8 * n))
                r.pos += 8 * n
        # The whole message as one struct: encapsulation, stamp, then fixed bytes and variable parts.
        fmt, start, self.fixed = "<4siI", 12, []
        for off, code, size in slots:
            self.fixed.append(template[start:off])
            fmt += f"{off - start}s{code}"
            start = off + size
        self.fixed.append(template[start:])
        fmt += f"{self.size - start}s"
        self._whole = struct.Struct(fmt)
        self.tagged = bool(tag_digits)
        self._placeholder = template[slots[0][0]:slots[0][0] + tag_digits] if tag_digits else b""
        # Positions in the unpacked tuple: the fixed chunks, and each array's slice (or none).
        self._chunk_at: list[int] = [3]
        self._array_at: list[tuple[int, int] | None] = []
        i = 4
        if tag_digits:
            self._chunk_at.append(i + 1)
            i += 2
        for n in lengths:
            if n:
                self._array_at.append((i, i + n))
                self._chunk_at.append(i + n)
                i += n + 1
            else:
                self._array_at.append(None)

    def pack(self, sec: int, nanosec: int, position: Sequence[float], velocity: Sequence[float],
             effort: Sequence[float]) -> bytes:
        """The same bytes as :func:`pack_joint_state` for this layout, in one ``struct`` call (the
        tag, if any, as its placeholder)."""
        args = [_CDR_LE, sec, nanosec]
        chunks = iter(self.fixed)
        if self.tagged:
            args += [next(chunks), self._placeholder]
        for values, n in zip((position, velocity, effort), self.lengths):
            if not n:
                continue
            if len(values) != n:
                raise ValueError(f"layout wants {n} values, got {len(values)}")
            args.append(next(chunks))
            args.extend(values)
        args.append(next(chunks))
        return self._whole.pack(*args)

    def unpack(self, buf: bytes):
        """(sec, nanosec, position, velocity, effort), or None if ``buf`` is not in this layout
        (the tag is not read here: el_msgs_shim.auth checks it)."""
        if len(buf) != self.size:
            return None
        parts = self._whole.unpack(buf)
        if parts[0] != _CDR_LE or any(parts[i] != chunk for i, chunk in zip(self._chunk_at, self.fixed)):
            return None
        position, velocity, effort = (parts[span[0]:span[1]] if span else () for span in self._array_at)
        return parts[1], parts[2], position, velocity, effort


def pack_header(sec: int, nanosec: int, frame_id: str) -> bytes:
    """Serialized std_msgs/Header (CDR little-endian, with encapsulation header)."""
    out = bytearray(_CDR_LE)
    out += _STAMP.pack(sec, nanosec)
    _pack_string(out, frame_id)
    return bytes(out)


def unpack_header_prefix(buf: bytes) -> tuple[int, int, str]:
    """(sec, nanosec, frame_id) of the std_msgs/Header a serialized message begins with."""
    if len(buf) < 16 or buf[:2] != _CDR_LE[:2]:
        raise MessageError(f"not a little-endian CDR message with a header ({len(buf)} bytes)")
    sec, nanosec = _STAMP.unpack_from(buf, 4)
    r = _Reader(buf)
    r.pos = 12
    return sec, nanosec, r.string("header.frame_id")


def unpack_header(buf: bytes) -> tuple[int, int, str]:
    """(sec, nanosec, frame_id) of a serialized std_msgs/Header."""
    sec, nanosec, frame_id = unpack_header_prefix(buf)
    end = 16 + len(frame_id.encode("utf-8")) + 1
    if len(buf) - end >= 8:
        raise MessageError(f"Header bytes have {len(buf) - end} bytes after the last field")
    return sec, nanosec, frame_id


def unpack_joint_state(buf: bytes) -> tuple[int, int, str, tuple[str, ...], tuple[float, ...], tuple[float, ...],
                                              tuple[float, ...]]:
    """(sec, nanosec, frame_id, names, position, velocity, effort) of a serialized JointState."""
    if len(buf) < 8:
        raise MessageError(f"JointState bytes too short ({len(buf)} bytes)")
    if buf[:2] != _CDR_LE[:2]:
        raise MessageError(f"unsupported CDR encapsulation {bytes(buf[:2]).hex()} (expected 0001, little-endian)")
    r = _Reader(buf)
    r._need(8, "header.stamp")
    sec, nanosec = _STAMP.unpack_from(buf, 4)
    r.pos = 12
    frame_id = r.string("header.frame_id")
    count = r.u32("name")
    if count > MAX_ARRAY:
        raise MessageError(f"name: {count} entries")
    names = tuple(r.string("name") for _ in range(count))
    position = r.doubles("position")
    velocity = r.doubles("velocity")
    effort = r.doubles("effort")
    # Fast DDS pads a payload's end up to 8-byte alignment (measured); anything more is not this type.
    if len(buf) - r.pos >= 8:
        raise MessageError(f"JointState bytes have {len(buf) - r.pos} bytes after the last field")
    return sec, nanosec, frame_id, names, position, velocity, effort


_BASIC_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2, "uint16": 2, "int32": 4,
                "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8}


def zero_padding(buf: bytes, msg_class: type) -> bytes:
    """``buf``, a serialized ``msg_class`` (XCDR1 little-endian), with every byte its value does not
    depend on set to zero: the alignment padding, the strings' terminators and the trailing bytes.

    Why: rclpy's serializer leaves its padding bytes as the memory held them, so one message
    serialized in two processes can differ there. A restarted node sends its last messages again
    and the recorder keeps a message once only if its bytes repeat (el_bag.bag.RecentMessages):
    what a node serializes with rclpy and may send again goes through this first.
    """
    out = bytearray(buf)
    end = _walk_struct(out, 4, msg_class)
    out[end:] = bytes(len(out) - end)
    return bytes(out)


def _align(out: bytearray, pos: int, size: int) -> int:
    gap = _pad(pos - 4, size)
    out[pos:pos + gap] = bytes(gap)
    return pos + gap


def _walk_struct(out: bytearray, pos: int, msg_class: Any) -> int:
    for slot in msg_class.SLOT_TYPES:
        pos = _walk(out, pos, slot)
    return pos


def _message_class(slot) -> type:
    module = __import__(".".join(slot.namespaces), fromlist=[slot.name])
    return getattr(module, slot.name)


def _walk(out: bytearray, pos: int, slot) -> int:
    """Past one field of type ``slot`` (a rosidl_parser.definition type) from ``pos``, zeroing its padding."""
    kind = type(slot).__name__
    if kind == "BasicType":
        size = _BASIC_SIZES[slot.typename]
        return _align(out, pos, size) + size
    if kind == "NamespacedType":
        return _walk_struct(out, pos, _message_class(slot))
    if kind in ("UnboundedString", "BoundedString"):
        pos = _align(out, pos, 4)
        end = pos + 4 + _U32.unpack_from(out, pos)[0]
        if end > pos + 4:
            out[end - 1] = 0          # its terminator, NUL in any well-formed message
        return end
    if kind in ("Array", "UnboundedSequence", "BoundedSequence"):
        if kind == "Array":
            count = slot.size
        else:
            pos = _align(out, pos, 4)
            count = _U32.unpack_from(out, pos)[0]
            pos += 4
        item = slot.value_type
        if type(item).__name__ == "BasicType":
            size = _BASIC_SIZES[item.typename]
            return _align(out, pos, size) + count * size if count else pos
        for _ in range(count):
            pos = _walk(out, pos, item)
        return pos
    raise MessageError(f"zero_padding: field type {kind} is not supported")
