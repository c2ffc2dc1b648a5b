"""Learning a run's start over DDS (el_msgs_shim.starts): the leader's answerer and the asker.

``python -m el_msgs_shim.start_rendezvous TIMEOUT_S``, with the run's ROS environment and the run
file's key in EL_RUN_KEY, prints the identity of the start the run's leader is in and exits 0, or
prints one line and exits 1 when no answer whose tag holds came within TIMEOUT_S seconds. A
launcher whose machine has no leader runs it before it starts its nodes.
"""
from __future__ import annotations

import os
import sys
import time

import rclpy
from rclpy.node import Node
from std_msgs.msg import Header

from el_msgs_shim import conventions as cv
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.errors import MessageError
from el_msgs_shim.starts import (
    START_ANSWER_TOPIC,
    START_QUERY_TOPIC,
    AnswerBudget,
    decode_query,
    encode_answer,
    encode_query,
    new_nonce,
    verify_answer,
)

# Volatile: an answer is for the query just asked, and a query for the leader that is up now.
RENDEZVOUS_QOS = cv.reliable(10, late_joiners=False)
ASK_EVERY_S = 0.5


class StartResponder:
    """Answers every query for the start's identity, within :class:`AnswerBudget`, on ``node``."""

    def __init__(self, node: Node, start_id: str, auth: Authenticator) -> None:
        self.start_id, self.auth, self.budget = start_id, auth, AnswerBudget()
        self.answered = self.dropped = 0
        self.pub = node.create_publisher(Header, START_ANSWER_TOPIC, RENDEZVOUS_QOS)
        self.sub = node.create_subscription(Header, START_QUERY_TOPIC, self.on_query, RENDEZVOUS_QOS, raw=True)

    def on_query(self, buf: bytes) -> None:
        if not self.budget.take():
            self.dropped += 1
            return
        try:
            nonce = decode_query(buf)
        except MessageError:
            self.dropped += 1
            return
        self.answered += 1
        self.pub.publish(encode_answer(self.start_id, nonce, self.auth))


def ask_start(node: Node, run_key: str, timeout_s: float) -> str:
    """The start identity the run's leader answers with, checked with ``run_key``;
    TimeoutError when no answer that holds came within ``timeout_s``."""
    nonce, found = new_nonce(), list[str]()
    pub = node.create_publisher(Header, START_QUERY_TOPIC, RENDEZVOUS_QOS)

    def on_answer(buf: bytes) -> None:
        start_id = verify_answer(buf, run_key, nonce)
        if start_id is not None and not found:
            found.append(start_id)
    sub = node.create_subscription(Header, START_ANSWER_TOPIC, on_answer, RENDEZVOUS_QOS, raw=True)
    deadline, asked = time.monotonic() + timeout_s, 0.0
    try:
        while not found and time.monotonic() < deadline:
            if time.monotonic() - asked >= ASK_EVERY_S:
                pub.publish(encode_query(nonce))
                asked = time.monotonic()
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)
    if not found:
        raise TimeoutError(f"no answer from the run's leader about its start within {timeout_s:g} s "
                           "(is the leader's machine up, in this domain and on these interfaces?)")
    return found[0]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    key = os.environ.get(cv.RUN_KEY_ENV)
    if len(args) != 1 or not key:
        print("error: el_msgs_shim.start_rendezvous TIMEOUT_S, with the run file's key in "
              f"{cv.RUN_KEY_ENV}", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node(f"el_start_query_{os.getpid()}")
    try:
        print(ask_start(node, key, float(args[0])), flush=True)
        return 0
    except TimeoutError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
