"""A delay line for one host's link: holds every packet netfilter queues to it for a delay (with
jitter) and then lets it pass.

The kernel here has no netem, so delay is made in user space: the host's nftables rules send the
packets of its link to NFQUEUE ``queue``, and this process, inside the host's network namespace,
answers each with an ACCEPT verdict once its time has come. It speaks nfnetlink_queue directly
over a netlink socket (the Python standard library only), asks for packet metadata and not their
contents, and batches verdicts, so the cost per packet is one parse and one heap entry.

Run as ``python -m el_bringup.deployment.delay_stage --queue 0 --delay-ms 5 --jitter-ms 2 --seed 1``
inside the namespace; it prints ``ready`` once bound and then runs until SIGTERM/SIGINT, when it
releases what it still holds (accepted) and writes its counters as one JSON line to stdout.
"""
from __future__ import annotations

import argparse
import heapq
import json
import os
import random
import select
import signal
import socket
import struct
import sys
import time

NETLINK_NETFILTER = 12
NFNL_SUBSYS_QUEUE = 3
NFQNL_MSG_PACKET, NFQNL_MSG_VERDICT, NFQNL_MSG_CONFIG = 0, 1, 2
NFQA_CFG_CMD, NFQA_CFG_PARAMS, NFQA_CFG_QUEUE_MAXLEN = 1, 2, 3
NFQNL_CFG_CMD_BIND, NFQNL_CFG_CMD_UNBIND = 1, 2
NFQNL_COPY_META = 1
NFQA_PACKET_HDR, NFQA_VERDICT_HDR = 1, 2
NF_ACCEPT = 1
NLM_F_REQUEST, NLM_F_ACK = 1, 4
NLMSG_ERROR, NLMSG_DONE = 2, 3
NLMSG_HDR = struct.Struct("=IHHII")
NFGEN_HDR = struct.Struct("!BBH")
NLA_HDR = struct.Struct("=HH")
# Enough for every packet of a busy link over a delay of a few hundred ms.
QUEUE_MAXLEN = 65536


class StageError(RuntimeError):
    """The netlink queue could not be bound."""


def _attr(kind: int, payload: bytes) -> bytes:
    raw = NLA_HDR.pack(NLA_HDR.size + len(payload), kind) + payload
    return raw + b"\0" * (-len(raw) % 4)


def _message(msg_type: int, queue: int, attrs: bytes, seq: int, flags: int = NLM_F_REQUEST) -> bytes:
    body = NFGEN_HDR.pack(socket.AF_UNSPEC, 0, queue) + attrs
    return NLMSG_HDR.pack(NLMSG_HDR.size + len(body), (NFNL_SUBSYS_QUEUE << 8) | msg_type, flags, seq, 0) + body


def _verdict(queue: int, packet_id: int) -> bytes:
    return _message(NFQNL_MSG_VERDICT, queue, _attr(NFQA_VERDICT_HDR, struct.pack("!II", NF_ACCEPT, packet_id)), 0)


def _packet_ids(buf: bytes):
    """The packet ids of the NFQNL_MSG_PACKET messages in one netlink datagram."""
    off = 0
    while off + NLMSG_HDR.size <= len(buf):
        length, mtype, _flags, _seq, _pid = NLMSG_HDR.unpack_from(buf, off)
        if length < NLMSG_HDR.size:
            break
        if mtype == (NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET:
            a = off + NLMSG_HDR.size + NFGEN_HDR.size
            end = off + length
            while a + NLA_HDR.size <= end:
                alen, akind = NLA_HDR.unpack_from(buf, a)
                if alen < NLA_HDR.size:
                    break
                if akind & 0x7FFF == NFQA_PACKET_HDR:
                    yield struct.unpack_from("!I", buf, a + NLA_HDR.size)[0]
                    break
                a += (alen + 3) & ~3
        elif mtype == NLMSG_ERROR:
            err = struct.unpack_from("=i", buf, off + NLMSG_HDR.size)[0]
            if err:
                raise StageError(f"netlink error {os.strerror(-err)}")
        off += (length + 3) & ~3


def _ack(sock: socket.socket, what: str) -> None:
    buf = sock.recv(65536)
    mtype = NLMSG_HDR.unpack_from(buf, 0)[1]
    if mtype == NLMSG_ERROR:
        err = struct.unpack_from("=i", buf, NLMSG_HDR.size)[0]
        if err:
            raise StageError(f"{what}: {os.strerror(-err)}")


def bind(queue: int) -> socket.socket:
    """A netlink socket bound to NFQUEUE ``queue``, copying packet metadata only."""
    sock = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, NETLINK_NETFILTER)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind((0, 0))
    sock.send(_message(NFQNL_MSG_CONFIG, queue, _attr(NFQA_CFG_CMD, struct.pack("!BxH", NFQNL_CFG_CMD_BIND, 0)),
                       1, NLM_F_REQUEST | NLM_F_ACK))
    _ack(sock, f"binding NFQUEUE {queue}")
    sock.send(_message(NFQNL_MSG_CONFIG, queue, _attr(NFQA_CFG_PARAMS, struct.pack("!IB", 0, NFQNL_COPY_META))
                       + _attr(NFQA_CFG_QUEUE_MAXLEN, struct.pack("!I", QUEUE_MAXLEN)), 2, NLM_F_REQUEST | NLM_F_ACK))
    _ack(sock, f"configuring NFQUEUE {queue}")
    return sock


def run(queue: int, delay_s: float, jitter_s: float, seed: int) -> dict:
    """Delay every queued packet by ``delay_s`` plus a uniform jitter in [-jitter_s, jitter_s]
    (never below zero) until SIGTERM; returns the counters."""
    rng = random.Random(seed)
    sock = bind(queue)
    sock.setblocking(False)
    stop = False

    def on_signal(signum, frame):
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print("ready", flush=True)
    held: list[tuple[float, int]] = []
    counts = {"packets": 0, "max_held": 0, "delay_ms": delay_s * 1e3, "jitter_ms": jitter_s * 1e3}
    while not stop:
        now = time.monotonic()
        wait = max(0.0, held[0][0] - now) if held else 0.2
        try:
            ready, _, _ = select.select([sock], [], [], wait)
        except InterruptedError:
            continue
        now = time.monotonic()
        if ready:
            while True:
                try:
                    buf = sock.recv(1 << 20)
                except BlockingIOError:
                    break
                for pid in _packet_ids(buf):
                    d = delay_s + (rng.uniform(-jitter_s, jitter_s) if jitter_s else 0.0)
                    heapq.heappush(held, (now + max(0.0, d), pid))
                    counts["packets"] += 1
            counts["max_held"] = max(counts["max_held"], len(held))
        due = []
        while held and held[0][0] <= now:
            due.append(_verdict(queue, heapq.heappop(held)[1]))
        if due:
            _send_all(sock, due)
    _send_all(sock, [_verdict(queue, pid) for _, pid in held])
    return counts


def _send_all(sock: socket.socket, messages: list[bytes]) -> None:
    # Several verdicts per datagram; a full socket buffer is waited out, not dropped.
    for i in range(0, len(messages), 64):
        chunk = b"".join(messages[i:i + 64])
        while True:
            try:
                sock.send(chunk)
                break
            except BlockingIOError:
                select.select([], [sock], [], 0.01)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="delay_stage", description=__doc__.splitlines()[0])
    ap.add_argument("--queue", type=int, default=0)
    ap.add_argument("--delay-ms", type=float, required=True)
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        counts = run(args.queue, args.delay_ms / 1e3, args.jitter_ms / 1e3, args.seed)
    except (StageError, OSError) as exc:
        print(f"error: delay stage on NFQUEUE {args.queue}: {exc}", file=sys.stderr, flush=True)
        return 1
    print(json.dumps(counts), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
