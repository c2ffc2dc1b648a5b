"""Starts of a run: what binds every tag and seal to one start of one run file.

A run file (el_experiment.runfile) can be started more than once, and its key is the same each
time. So the nodes never hold the run file's key itself: each start of the run has a fresh
identity, 32 hex digits drawn by the launcher of the run's leader, and the nodes of that start
tag, check and seal with the start's key, ``HMAC-SHA256(run key, "el-run-start" NUL identity)``.
A tag or a seal made in one start holds in no other; the identity itself is no secret.

The other machines' launchers, and ``scripts/el ctl --run-file``, learn the identity from the
leader by challenge and answer: the asker publishes a fresh nonce on START_QUERY_TOPIC (a
std_msgs/Header whose frame_id is the nonce), and the leader answers on START_ANSWER_TOPIC with
frame_id ``<identity>.<nonce>``, tagged with the start's key (el_msgs_shim.auth). Only a holder of
the run key can derive that key, so only the asker can check the answer, and no answer recorded
earlier holds for a fresh nonce: a stranger can delay a start (as any flood on a domain can) but
cannot make a machine join another start.

Free of ROS: bytes in, bytes out.
"""
from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import time

from el_msgs_shim.auth import Authenticator, base_frame
from el_msgs_shim.cdr import pack_header, unpack_header
from el_msgs_shim.errors import MessageError

START_ENV = "EL_RUN_START"          # the nodes' environment: the identity of their start
START_DIGITS = 32
NONCE_DIGITS = 32
START_QUERY_TOPIC = "/el/run_start/query"
START_ANSWER_TOPIC = "/el/run_start/answer"
ANSWERS_PER_S = 20.0                 # a leader answers at most this many queries a second
_HEX = re.compile(r"[0-9a-f]+")
_DOMAIN = b"el-run-start\x00"


class StartError(ValueError):
    """A start identity that is not one (its text names where it came from)."""


def new_start_id() -> str:
    """A fresh start identity: 32 hex digits no earlier start can have drawn."""
    return secrets.token_hex(START_DIGITS // 2)


def _hex(text: str, digits: int) -> bool:
    return len(text) == digits and bool(_HEX.fullmatch(text))


def check_start_id(value: object, where: str) -> str:
    """``value`` if it is a start identity; :class:`StartError` naming ``where`` otherwise."""
    if not isinstance(value, str) or not _hex(value, START_DIGITS):
        raise StartError(f"{where}: {value!r} is not a start identity ({START_DIGITS} lower-case hex digits)")
    return value


def start_key(run_key: str, start_id: str) -> str:
    """The key the nodes of start ``start_id`` of the run with ``run_key`` tag and seal with (hex)."""
    check_start_id(start_id, "start_key")
    return hmac.new(run_key.encode(), _DOMAIN + start_id.encode(), hashlib.sha256).hexdigest()


def new_nonce() -> str:
    return secrets.token_hex(NONCE_DIGITS // 2)


def encode_query(nonce: str) -> bytes:
    """A query for the start identity, serialized (std_msgs/Header, untagged: anyone may ask)."""
    return pack_header(0, 0, nonce)


def decode_query(buf: bytes) -> str:
    """The nonce of a serialized query; :class:`MessageError` for anything else."""
    _, _, nonce = unpack_header(buf)
    if not _hex(nonce, NONCE_DIGITS):
        raise MessageError(f"start query: frame_id {nonce[:80]!r} is not a nonce of {NONCE_DIGITS} hex digits")
    return nonce


def encode_answer(start_id: str, nonce: str, auth: Authenticator) -> bytes:
    """The leader's answer to ``nonce``: its start identity, tagged with the start's key (``auth``)."""
    return auth.sign(START_ANSWER_TOPIC, pack_header(0, 0, auth.frame(f"{start_id}.{nonce}")))


def verify_answer(buf: bytes, run_key: str, nonce: str) -> str | None:
    """The start identity an answer to ``nonce`` gives, if its tag holds under the key of that start
    of the run with ``run_key``; None for an answer to another query, a forged or an old one."""
    try:
        _, _, frame = unpack_header(buf)
        start_id, _, answered = base_frame(frame).partition(".")
        if answered != nonce or not _hex(start_id, START_DIGITS):
            return None
        Authenticator(start_key(run_key, start_id)).check(START_ANSWER_TOPIC, buf)
    except MessageError:
        return None
    return start_id


class AnswerBudget:
    """A token bucket: at most ``per_s`` answers a second on average, ``burst`` at once, so that a
    flood of queries costs the leader a check each and nothing more."""

    def __init__(self, per_s: float = ANSWERS_PER_S, burst: int = 10, clock=time.monotonic) -> None:
        self.per_s, self.burst, self.clock = per_s, burst, clock
        self.tokens, self.at = float(burst), clock()

    def take(self) -> bool:
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.at) * self.per_s)
        self.at = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True
