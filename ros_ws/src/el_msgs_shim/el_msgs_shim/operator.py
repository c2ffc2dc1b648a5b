"""An operator's changes to a running run, sealed with the run's key.

A gain of an agent (``mu``, ``eta``, ...) changes by a ROS parameter set: ``scripts/el ctl``
sends it in one atomic set (rcl_interfaces/srv/SetParametersAtomically) beside a seal, the
parameter ``operator_token`` = ``<nonce>:<tag>``, where the tag is the HMAC-SHA256 with the run's
key of the node's name, the nonce and every other parameter's name and value. A request of the
topology manager (``hold on``, ``outage estimate off``, ``switch 2``) goes to its service
``~/operator_request`` as the seal, a space and the words, sealed over ``operator_request`` =
the words. The node takes the change only when the seal holds and its nonce is new, so a process
on the domain without the run's key cannot change the run, and nobody can replay a seal it read
back from a node (``ros2 param get``).

``open_control`` (the launcher's ``--open-control``) takes every change unsealed, so that ``ros2
param set`` and ``ros2 service call`` work from anywhere on the domain: the run's control is then
open to the whole domain.

Free of ROS: names and values in, a reason out.
"""
from __future__ import annotations

import hashlib
import hmac
import secrets
from collections.abc import Iterable, Mapping
from typing import Any

from el_msgs_shim.errors import Unauthenticated

TOKEN_PARAMETER = "operator_token"
OPERATOR_REQUEST = "operator_request"
NONCE_DIGITS = 32
TAG_DIGITS = 64
OPEN_CONTROL_ENV = "EL_OPEN_CONTROL"   # "1": the launcher's --open-control
_SEEN_KEPT = 100_000                   # nonces remembered; a key holder is the only one who adds


def _plain(value: Any) -> Any:
    """A parameter's value as both ends see it: an array (rclpy gives array.array) as a list."""
    return value if isinstance(value, (str, bytes, bool, int, float)) or value is None else list(value)


def _canonical(node: str, nonce: str, changes: Mapping[str, Any]) -> bytes:
    body = "\n".join(f"{name}={_plain(changes[name])!r}" for name in sorted(changes))
    return f"{node.lstrip('/')}\n{nonce}\n{body}".encode()


def seal(key: str, node: str, changes: Mapping[str, Any], nonce: str | None = None) -> str:
    """The ``operator_token`` value that makes ``changes`` (parameter name -> value) of ``node``
    acceptable to a node holding ``key``."""
    nonce = nonce or secrets.token_hex(NONCE_DIGITS // 2)
    tag = hmac.new(key.encode(), _canonical(node, nonce, changes), hashlib.sha256).hexdigest()
    return f"{nonce}:{tag}"


def _refused(why: str) -> Unauthenticated:
    return Unauthenticated(f"not authenticated: {why}")


class OperatorGate:
    """What a node asks of a change before it takes it.

    Parameters
    ----------
    node : str
        The node's name, as the seal names it (``agent_3``, ``topology_manager``).
    key : str or None
        The run's key; None (a node started by hand): every change is taken unsealed.
    open_control : bool
        Take unsealed changes too (the launcher's ``--open-control``).
    seen : iterable of str
        Nonces already used (from the node's journal, for a node started again).
    """

    def __init__(self, node: str, key: str | None, open_control: bool = False, seen: Iterable[str] = ()) -> None:
        self.node, self.key, self.open = node, key, open_control or not key
        self.seen: set[str] = set(seen)

    def admit(self, changes: Mapping[str, Any]) -> str | None:
        """The nonce of a sealed change that holds ("" for an unsealed one taken under open control);
        raises :class:`Unauthenticated` with the reason otherwise. ``changes`` holds every
        parameter of the set, the token among them."""
        token = changes.get(TOKEN_PARAMETER)
        rest = {n: v for n, v in changes.items() if n != TOKEN_PARAMETER}
        if not rest:
            raise _refused(f"{TOKEN_PARAMETER} is set with the change it seals, never alone")
        if token is None or token == "":
            if self.open:
                return ""
            raise _refused("an operator's change must be sealed with the run's key (scripts/el ctl with the "
                               "run directory or the run file; or start the run with --open-control)")
        nonce, sep, tag = str(token).partition(":")
        if not self.key:
            raise _refused("this node has no run key to check the seal with")
        if not sep or len(nonce) != NONCE_DIGITS or len(tag) != TAG_DIGITS:
            raise _refused(f"{TOKEN_PARAMETER} is not a seal (<{NONCE_DIGITS} hex>:<{TAG_DIGITS} hex>)")
        if not hmac.compare_digest(seal(self.key, self.node, rest, nonce).encode(), str(token).encode()):
            raise _refused("its seal does not hold (not made with this run's key for this change of this node)")
        if nonce in self.seen:
            raise _refused("its seal was used before (a replayed change)")
        if len(self.seen) >= _SEEN_KEPT:
            raise _refused(f"{_SEEN_KEPT} sealed changes taken already")
        self.seen.add(nonce)
        return nonce
