"""Writer authentication: a message of the run's own topics carries a tag made with the run's key.

Every message of those topics has a std_msgs/Header first, and its ``frame_id`` names the writer
(``agent_3``, ``leader``, ``recorder``, ``el_start``). With the run's key the writer appends
``#`` and a 32-hex-digit tag: the keyed BLAKE2b-128 of the topic name, a NUL, and the serialized
message's bytes before and after the tag's digits (less the 4-byte encapsulation header, whose
options the middleware's padding may change and whose kind every reader checks, and any
trailing zeros, which the padding may add). A reader with the key recomputes it
and refuses a message whose tag is missing or does not hold, so a stranger on the domain (a
process without the key) cannot put a sample, a start, a progress report or a gain change into
the run, however well formed; the topic in the tag keeps a genuine message from counting on
another topic. The tag sits at a fixed place in the CDR bytes (after the 4-byte encapsulation
header, the 8-byte stamp and the frame_id's length), so signing and checking never decode the
rest of the message.

Keyed BLAKE2b is a MAC by design (RFC 7693, section 2.9) and measured four times cheaper per
message here than HMAC-SHA256, which matters at a dozen messages per step; the rarer topology
updates keep their HMAC-SHA256 (conventions.topology_auth).

Without a key (a node started by hand, outside a launcher) nothing is signed or checked. Free of
ROS: bytes in, bytes out.
"""
from __future__ import annotations

import hashlib
import hmac
import struct

from el_msgs_shim.errors import MessageError, Unauthenticated

TAG_DIGITS = 32                      # hex digits of the 16-byte tag
SEPARATOR = "#"
PLACEHOLDER = "0" * TAG_DIGITS
_FRAME_LEN_AT = 12                   # CDR: encapsulation (4), stamp (8), then frame_id's u32 length
_FRAME_AT = 16
_U32 = struct.Struct("<I")
_SEPARATOR_BYTE = ord(SEPARATOR)


def signed_frame(base: str) -> str:
    """The frame_id a keyed writer serializes before :meth:`Authenticator.sign` fills the tag in."""
    return f"{base}{SEPARATOR}{PLACEHOLDER}"


def base_frame(frame_id: str) -> str:
    """The writer's name in a frame_id, with or without a tag."""
    head, sep, tail = frame_id.rpartition(SEPARATOR)
    return head if sep and len(tail) == TAG_DIGITS else frame_id


class Authenticator:
    """Signs and checks messages with one run's key (hex or any text); ``key`` None: neither."""

    def __init__(self, key: str | None) -> None:
        self.key = key.encode() if key else None
        self._keyed: dict[str, hashlib.blake2b] = {}   # per topic: the keyed hash of its name, to copy

    @property
    def enabled(self) -> bool:
        return self.key is not None

    def frame(self, base: str) -> str:
        """The frame_id to serialize: with the tag's placeholder when keyed."""
        return signed_frame(base) if self.key else base

    def _keyed_hash(self, topic: str):
        keyed = self._keyed[topic] = hashlib.blake2b(topic.encode() + b"\x00", key=self.key or b"",
                                                     digest_size=TAG_DIGITS // 2)
        return keyed

    # sign and check are the cost of authentication, a dozen times a step in every node: each is
    # written out whole, with the fewest calls into C there can be (measured: 1.2 us each here,
    # against 1.7 with the span and the tag in functions of their own).
    def sign(self, topic: str, buf: bytes) -> bytes:
        """``buf`` (serialized with :meth:`frame`) with its tag filled in; unchanged without a key."""
        if self.key is None:
            return buf
        # Written by frame(): the placeholder's place is known from the frame_id's length alone.
        end = _FRAME_AT - 1 + _U32.unpack_from(buf, _FRAME_LEN_AT)[0]
        start = end - TAG_DIGITS
        h = (self._keyed.get(topic) or self._keyed_hash(topic)).copy()
        # Not the encapsulation header: the readers refuse any but little-endian CDR, and the
        # middleware may pad a payload to 4 bytes and say so in its options (measured: a 58-byte
        # Header arrived as 60); for the same reason not the trailing zeros either.
        h.update(buf[4:start])
        tail = buf[end:]
        h.update(tail.rstrip(b"\x00"))
        return buf[:start] + h.hexdigest().encode() + tail

    def check(self, topic: str, buf: bytes) -> None:
        """Raise :class:`MessageError` unless ``buf`` carries this run's tag for ``topic``."""
        if self.key is None:
            return
        if len(buf) < _FRAME_AT:
            raise MessageError(f"message of {len(buf)} bytes has no header")
        n = _U32.unpack_from(buf, _FRAME_LEN_AT)[0]   # counts the terminating NUL
        end = _FRAME_AT + n - 1
        start = end - TAG_DIGITS
        if n < TAG_DIGITS + 2 or end >= len(buf) or buf[start - 1] != _SEPARATOR_BYTE:
            raise Unauthenticated("not authenticated: its frame_id carries no tag (a writer without the run's key)")
        h = (self._keyed.get(topic) or self._keyed_hash(topic)).copy()
        h.update(buf[4:start])
        h.update(buf[end:].rstrip(b"\x00"))
        if not hmac.compare_digest(h.hexdigest().encode(), buf[start:end]):
            raise Unauthenticated("not authenticated: its tag does not hold (not written with this run's key)")
