"""Writer authentication: a message of the run's own topics carries a tag made with the run's key.

Every message of those topics has a std_msgs/Header first, and its ``frame_id`` names the writer
(``agent_3``, ``leader``, ``recorder``, ``el_start``). With the run's key the writer appends
``#`` and a 32-hex-digit tag: the keyed BLAKE2b-128 of the topic name, a NUL, and the serialized
message's bytes before and after the tag's digits (less the encapsulation's options and any
trailing zeros, which the middleware's padding may change). A reader with the key recomputes it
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
from typing import Optional

from el_msgs_shim.errors import MessageError, Unauthenticated

TAG_DIGITS = 32                      # hex digits of the 16-byte tag
SEPARATOR = "#"
PLACEHOLDER = "0" * TAG_DIGITS
_FRAME_LEN_AT = 12                   # CDR: encapsulation (4), stamp (8), then frame_id's u32 length
_FRAME_AT = 16
_U32 = struct.Struct("<I")


def signed_frame(base: str) -> str:
    """The frame_id a keyed writer serializes before :meth:`Authenticator.sign` fills the tag in."""
    return f"{base}{SEPARATOR}{PLACEHOLDER}"


def base_frame(frame_id: str) -> str:
    """The writer's name in a frame_id, with or without a tag."""
    head, sep, tail = frame_id.rpartition(SEPARATOR)
    return head if sep and len(tail) == TAG_DIGITS else frame_id


def _tag_span(buf: bytes) -> tuple[int, int]:
    """(start, end) of the tag's digits in a serialized Header-first message; MessageError when
    its frame_id carries none."""
    if len(buf) < _FRAME_AT:
        raise MessageError(f"message of {len(buf)} bytes has no header")
    n = _U32.unpack_from(buf, _FRAME_LEN_AT)[0]   # counts the terminating NUL
    end = _FRAME_AT + n - 1
    start = end - TAG_DIGITS
    if n < TAG_DIGITS + 2 or end >= len(buf) or buf[start - 1] != ord(SEPARATOR):
        raise Unauthenticated("not authenticated: its frame_id carries no tag (a writer without the run's key)")
    return start, end


class Authenticator:
    """Signs and checks messages with one run's key (hex or any text); ``key`` None: neither."""

    def __init__(self, key: Optional[str]) -> None:
        self.key = key.encode() if key else None
        self._keyed: dict[str, "hashlib._Hash"] = {}   # per topic: the keyed hash of its name, to copy

    @property
    def enabled(self) -> bool:
        return self.key is not None

    def frame(self, base: str) -> str:
        """The frame_id to serialize: with the tag's placeholder when keyed."""
        return signed_frame(base) if self.key else base

    def _tag(self, topic: str, buf: bytes, start: int, end: int) -> bytes:
        keyed = self._keyed.get(topic)
        if keyed is None:
            keyed = self._keyed[topic] = hashlib.blake2b(topic.encode() + b"\x00", key=self.key or b"",
                                                         digest_size=TAG_DIGITS // 2)
        h = keyed.copy()
        # Not the encapsulation's options nor trailing zeros: the middleware may pad a payload to
        # 4 bytes and say so there (measured: a 58-byte Header arrived as 60), which changes
        # neither the message nor, so, its tag.
        h.update(buf[:2])
        h.update(buf[4:start])
        h.update(buf[end:].rstrip(b"\x00"))
        return h.hexdigest().encode()

    def sign(self, topic: str, buf: bytes) -> bytes:
        """``buf`` (serialized with :meth:`frame`) with its tag filled in; unchanged without a key."""
        if self.key is None:
            return buf
        start, end = _tag_span(buf)
        return buf[:start] + self._tag(topic, buf, start, end) + buf[end:]

    def check(self, topic: str, buf: bytes) -> None:
        """Raise :class:`MessageError` unless ``buf`` carries this run's tag for ``topic``."""
        if self.key is None:
            return
        start, end = _tag_span(buf)
        if not hmac.compare_digest(self._tag(topic, buf, start, end), bytes(buf[start:end])):
            raise Unauthenticated("not authenticated: its tag does not hold (not written with this run's key)")
