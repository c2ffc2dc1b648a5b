"""The prologue of every callback of a node that takes the run's messages: check the writer's
tag (el_msgs_shim.auth), decode and validate (el_msgs_shim.conventions), and refuse what fails,
counted and named in a throttled warning. A node mixes :class:`MessageChecks` in and reports
:meth:`MessageChecks.refusals` with its other counters."""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

from el_msgs_shim.errors import MessageError, Unauthenticated

if TYPE_CHECKING:
    from el_msgs_shim.auth import Authenticator
    from el_msgs_shim.params import ThrottledWarning

T = TypeVar("T")


class MessageChecks:
    """Mixin: ``auth`` and ``warn`` are the node's; the counters start at 0 for every node."""

    if TYPE_CHECKING:
        auth: Authenticator
        warn: ThrottledWarning

    dropped = 0            # messages dropped, for any reason
    unauthenticated = 0    # ... of which without this run's tag (a writer without the key)

    def drop(self, kind: str, text: str) -> None:
        """One message dropped, of ``kind`` (the warnings are throttled per kind)."""
        self.dropped += 1
        self.warn(kind, f"dropped a message: {text}")

    def refuse(self, topic: str, exc: Exception) -> None:
        """A message that is malformed or not tagged with the run's key: dropped, and counted."""
        if isinstance(exc, Unauthenticated):
            self.unauthenticated += 1
            self.drop("unauthenticated", f"on {topic}: {exc}")
        else:
            self.drop("malformed", f"on {topic}: {exc}")

    def checked(self, topic: str, msg: bytes, decode: Callable[[bytes], T]) -> T | None:
        """``decode(msg)`` once ``msg`` carries the run's tag for ``topic``; None (refused) when
        either fails with a MessageError."""
        try:
            self.auth.check(topic, msg)
            return decode(msg)
        except MessageError as exc:
            self.refuse(topic, exc)
            return None

    def refusals(self) -> dict[str, int]:
        """The counters, for the node's report."""
        return {"dropped": self.dropped, "unauthenticated": self.unauthenticated}
