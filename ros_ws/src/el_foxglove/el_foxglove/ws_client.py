"""A Foxglove WebSocket client written from the protocol's specification (foxglove.websocket.v1,
github.com/foxglove/ws-protocol, docs/spec.md), with the standard library only: the RFC 6455
handshake and framing, then the protocol's JSON and binary messages. Independent of the SDK the
bridge serves with: the tests watch a run with it, and ``scripts/el bench foxglove`` makes the
bridge send everything to it.

Server to client: text ``serverInfo``, ``advertise`` {channels: [{id, topic, encoding,
schemaName, schema, schemaEncoding}]}, ``unadvertise``, ``status``; binary opcode 0x01 message
data (u32 subscription id, u64 log time [ns], payload), 0x02 time (u64 [ns]). Client to server:
text ``subscribe`` {subscriptions: [{id, channelId}]}.
"""
from __future__ import annotations

import base64
import contextlib
import json
import os
import re
import socket
import struct
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
"""Offered in this order: the SDK's servers speak foxglove.sdk.v1 (the same messages under the
name the protocol took when it moved into the SDK), older servers foxglove.websocket.v1."""


class ProtocolError(RuntimeError):
    pass


@dataclass
class Message:
    subscription: int
    log_time_ns: int
    payload: bytes


@dataclass
class FoxgloveClient:
    host: str
    port: int
    sock: socket.socket = field(init=False)
    buf: bytes = b""
    server_info: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)      # channel id -> advertisement
    times: list = field(default_factory=list)
    subscribed: set = field(default_factory=set)      # channel ids
    statuses: list = field(default_factory=list)      # the server's status messages
    recv_timeout_s: float = 2.0   # how long receive() waits for a byte before TimeoutError [s]
    _parts: list = field(default_factory=list, init=False, repr=False)   # a fragmented message so far
    _opcode: int | None = field(default=None, init=False, repr=False)

    def connect(self, timeout_s: float) -> None:
        """Connect and finish the WebSocket handshake, retrying until ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection((self.host, self.port), timeout=self.recv_timeout_s)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {self.host}:{self.port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}\r\n\r\n").encode())
        while b"\r\n\r\n" not in self.buf:
            try:
                self._fill()
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        lines = head.decode().split("\r\n")
        if " 101 " not in lines[0]:
            raise ProtocolError(f"handshake refused: {lines[0]}")
        headers = {k.strip().lower(): v.strip() for k, v in (line.split(":", 1) for line in lines[1:])}
        if headers.get("sec-websocket-protocol") not in SUBPROTOCOLS:
            raise ProtocolError(f"server chose subprotocol {headers.get('sec-websocket-protocol')!r}")

    def _fill(self) -> None:
        chunk = self.sock.recv(65536)
        if not chunk:
            raise ProtocolError("connection closed")
        self.buf += chunk

    def _need(self, n: int) -> None:
        while len(self.buf) < n:
            self._fill()

    def _frame(self) -> tuple[int, bytes]:
        """One whole message (continuations joined): (opcode, payload). A frame is taken from the
        buffer only once it is whole, and the fragments of a message are kept across calls, so a
        receive that times out loses nothing."""
        while True:
            self._need(2)
            b0, b1 = self.buf[0], self.buf[1]
            n, off = b1 & 0x7F, 2
            if n == 126:
                self._need(4)
                n, off = struct.unpack_from(">H", self.buf, 2)[0], 4
            elif n == 127:
                self._need(10)
                n, off = struct.unpack_from(">Q", self.buf, 2)[0], 10
            if b1 & 0x80:
                raise ProtocolError("a server frame is masked")
            self._need(off + n)
            payload, self.buf = self.buf[off:off + n], self.buf[off + n:]
            op = b0 & 0x0F
            if op == 0x9:      # ping: answer, keep reading
                self._send(0xA, payload)
                continue
            if op in (0x1, 0x2):
                self._opcode = op
            self._parts.append(payload)
            if b0 & 0x80:
                opcode, whole = self._opcode if self._opcode is not None else op, b"".join(self._parts)
                self._opcode, self._parts = None, []
                return opcode, whole

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode]) + (bytes([0x80 | n]) if n < 126 else
                                         bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                                         bytes([0x80 | 127]) + struct.pack(">Q", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def send_json(self, doc: dict) -> None:
        self._send(0x1, json.dumps(doc).encode())

    def subscribe(self, channel_ids: dict[int, int]) -> None:
        """``channel_ids``: subscription id -> channel id."""
        self.send_json({"op": "subscribe", "subscriptions": [{"id": s, "channelId": c}
                                                              for s, c in channel_ids.items()]})

    def receive(self):
        """The next message: a dict (text op), a :class:`Message`, or None for a time message;
        TimeoutError when nothing came for ``recv_timeout_s``."""
        opcode, payload = self._frame()
        if opcode == 0x8:
            raise ProtocolError("server closed the connection")
        if opcode == 0x1:
            doc = json.loads(payload)
            if doc.get("op") == "serverInfo":
                self.server_info = doc
            elif doc.get("op") == "advertise":
                for ch in doc["channels"]:
                    self.channels[ch["id"]] = ch
            elif doc.get("op") == "status":
                self.statuses.append(doc)
            elif doc.get("op") == "unadvertise":
                for cid in doc["channelIds"]:
                    self.channels.pop(cid, None)
            return doc
        if payload[:1] == b"\x01":
            sub, log_time = struct.unpack_from("<IQ", payload, 1)
            return Message(sub, log_time, payload[13:])
        if payload[:1] == b"\x02":
            self.times.append(struct.unpack_from("<Q", payload, 1)[0])
            return None
        raise ProtocolError(f"unknown binary opcode {payload[:1]!r}")

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._send(0x8, struct.pack(">H", 1000))
        self.sock.close()


def watch(port: int, seconds: float, host: str = "127.0.0.1", once_subscribed: Collection[str] = (),
          then: Callable[[], None] | None = None) -> tuple[FoxgloveClient, dict]:
    """Connect (retrying while the server starts), subscribe to every channel as it is
    advertised, and gather messages per topic until the server leaves or ``seconds`` pass.

    ``then`` is called once, as soon as every topic of ``once_subscribed`` is subscribed to (at
    once when there are none): a caller that holds the run back can let it go from there. A
    server that sends nothing for a while (a run that waits) has not left.
    """
    client = FoxgloveClient(host, port)
    client.connect(timeout_s=min(seconds, 120.0))
    got: dict[str, list[Message]] = {}
    deadline = time.monotonic() + seconds
    retries = 100
    waiting = set(once_subscribed) if then is not None else set()
    if then is not None and not waiting:
        then()
    try:
        while time.monotonic() < deadline:
            try:
                m = client.receive()
            except TimeoutError:
                continue
            if isinstance(m, dict) and m.get("op") == "advertise":
                # A channel made while the client connects can be advertised twice: one subscription each.
                new = {ch["id"]: ch["id"] for ch in m["channels"] if ch["id"] not in client.subscribed}
                client.subscribed.update(new)
                client.subscribe(new)
                if waiting:
                    waiting -= {client.channels[c]["topic"] for c in new}
                    if not waiting:
                        then()  # type: ignore[misc]
            elif isinstance(m, dict) and m.get("op") == "status" and retries > 0:
                # Advertised to this client before the server counts it as the client's: asked again.
                unknown = re.fullmatch(r"Unknown channel ID: (\d+)", m.get("message", ""))
                if unknown and int(unknown.group(1)) in client.channels:
                    retries -= 1
                    time.sleep(0.05)
                    client.subscribe({int(unknown.group(1)): int(unknown.group(1))})
            elif isinstance(m, Message):
                got.setdefault(client.channels[m.subscription]["topic"], []).append(m)
    except (OSError, ProtocolError):
        pass   # the server stopped
    return client, got
