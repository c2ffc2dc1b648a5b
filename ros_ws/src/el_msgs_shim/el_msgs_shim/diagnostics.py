"""The messages on diagnostic_msgs/DiagnosticArray that shape or describe a run: the topology
manager's updates on /el/topology (validated, authenticated, checked against the scenario's
schedule) and the launcher's events on /el/events.
"""
from __future__ import annotations

import hashlib
import hmac
import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from el_core.graphs import Edge
from el_core.inbox import Topology
from el_core.node_config import ARM_MARKERS_PER_S, CLOCK_EVERY_STEPS, LOCKSTEP_WINDOW  # noqa: F401  (cv. names)
from el_msgs_shim.conventions import ns_to_time, time_to_ns
from el_msgs_shim.errors import MessageError  # callers catch cv.MessageError


@dataclass(frozen=True)
class TopologyUpdate:
    """Edges (source, target, weight) of G_A and G_B holding on [from_ns, until_ns) (until -1: for ever)."""

    from_ns: int
    until_ns: int
    sigma: int
    sensing: tuple[tuple[int, int, float], ...]
    estimate: tuple[tuple[int, int, float], ...]
    sensing_outage: bool = False
    estimate_outage: bool = False
    origin: str = "schedule"   # "operator" where a request of the manager's services shapes it
    auth: str = ""             # topology_auth of the other fields with the run's key ("" without one)

    def canonical(self) -> bytes:
        """Every field but ``auth``, as the text the authentication covers."""
        edges = lambda es: " ".join(f"{j}->{i}:{float(w)!r}" for j, i, w in es)  # noqa: E731
        return (f"{self.from_ns}|{self.until_ns}|{self.sigma}|{edges(self.sensing)}|{edges(self.estimate)}|"
                f"{int(self.sensing_outage)}{int(self.estimate_outage)}|{self.origin}").encode()


def topology_auth(update: TopologyUpdate, key: str) -> str:
    """HMAC-SHA256 of the update's fields with the run's key, hex."""
    return hmac.new(key.encode(), update.canonical(), hashlib.sha256).hexdigest()


def _edge_values(edges: Iterable[tuple[int, int, float]]) -> list[KeyValue]:
    return [KeyValue(key=f"{j}->{i}", value=repr(float(w))) for j, i, w in edges]


def encode_topology(update: TopologyUpdate) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_time(update.from_ns)
    msg.header.frame_id = "el_topology"
    ok = DiagnosticStatus.OK
    msg.status = [
        DiagnosticStatus(level=ok, name="G_A", hardware_id="sensing",
                         message="outage" if update.sensing_outage else f"G_A,{update.sigma}",
                         values=_edge_values(update.sensing)),
        DiagnosticStatus(level=ok, name="G_B", hardware_id="estimate",
                         message="outage" if update.estimate_outage else f"G_B,{update.sigma}",
                         values=_edge_values(update.estimate)),
        DiagnosticStatus(level=ok, name="schedule", hardware_id="el_topology", message=f"sigma={update.sigma}",
                         values=[KeyValue(key="sigma", value=str(update.sigma)),
                                 KeyValue(key="valid_until_ns", value=str(update.until_ns)),
                                 KeyValue(key="origin", value=update.origin),
                                 KeyValue(key="auth", value=update.auth)]),
    ]
    return msg


EVENT_LEVELS = {"partition": DiagnosticStatus.WARN, "reconnect": DiagnosticStatus.OK, "kill": DiagnosticStatus.ERROR,
                "died": DiagnosticStatus.ERROR, "restart": DiagnosticStatus.WARN}


def encode_event(event: dict) -> DiagnosticArray:
    """One launcher event (a line of DIR/events.jsonl) as a DiagnosticArray: status name
    ``el/<kind>``, hardware_id the host or node it hit, every field a KeyValue; the header stamp
    is the simulated time it happened at."""
    msg = DiagnosticArray()
    t = event.get("t_s")
    msg.header.stamp = ns_to_time(round(float(t) * 1e9) if isinstance(t, (int, float)) and t >= 0 else 0)
    msg.header.frame_id = "el_events"
    kind = str(event.get("kind", "?"))
    target = str(event.get("target", ""))
    msg.status = [DiagnosticStatus(level=EVENT_LEVELS.get(kind, DiagnosticStatus.OK), name=f"el/{kind}",
                                   hardware_id=target, message=f"{kind} {target}".strip(),
                                   values=[KeyValue(key=str(k), value=str(v)) for k, v in event.items()])]
    return msg


def _parse_edges(status: DiagnosticStatus, n_max: int) -> tuple[tuple[int, int, float], ...]:
    edges = []
    for kv in status.values:
        try:
            j_txt, i_txt = kv.key.split("->")
            j, i, w = int(j_txt), int(i_txt), float(kv.value)
        except ValueError as exc:
            raise MessageError(f"{status.name}: edge {kv.key!r}={kv.value!r} is not 'j->i'=weight") from exc
        if not (0 <= j <= n_max and 1 <= i <= n_max and j != i):
            raise MessageError(f"{status.name}: edge {kv.key} names an unknown agent or enters the leader")
        if not (math.isfinite(w) and w > 0):
            raise MessageError(f"{status.name}: edge {kv.key} has weight {kv.value}")
        edges.append((j, i, w))
    return tuple(edges)


def decode_topology(msg: DiagnosticArray, n_followers: int) -> TopologyUpdate:
    by_name = {s.name: s for s in msg.status}
    for name in ("G_A", "G_B", "schedule"):
        if name not in by_name:
            raise MessageError(f"topology message has no status {name!r}")
    sched = {kv.key: kv.value for kv in by_name["schedule"].values}
    try:
        sigma, until = int(sched["sigma"]), int(sched["valid_until_ns"])
    except (KeyError, ValueError) as exc:
        raise MessageError(f"topology schedule {sched} lacks sigma or valid_until_ns") from exc
    origin = sched.get("origin", "schedule")
    if origin not in ("schedule", "operator"):
        raise MessageError(f"topology origin {origin[:40]!r} is neither 'schedule' nor 'operator'")
    return TopologyUpdate(time_to_ns(msg.header.stamp), until, sigma,
                          _parse_edges(by_name["G_A"], n_followers), _parse_edges(by_name["G_B"], n_followers),
                          by_name["G_A"].message == "outage", by_name["G_B"].message == "outage", origin,
                          sched.get("auth", "")[:128])


def topology_mismatch(update: TopologyUpdate, expected: dict, key: str | None = None) -> str | None:
    """Why ``update`` is not from the run's own topology manager (None if it is).

    With the run's key: its authentication must hold (the manager's operator changes pass, a
    stranger's update does not). Without one (nodes started by hand): it must be the scenario's
    segment starting at its time, announced up to at most that segment's end."""
    if key is not None:
        if update.auth and hmac.compare_digest(update.auth, topology_auth(replace(update, auth=""), key)):
            return None
        return "its authentication does not hold (not sent by this run's topology manager)"
    seg = expected.get(update.from_ns)
    if seg is None:
        return f"no change of the scenario's schedule at t = {update.from_ns / 1e9:g} s"
    want = (update.origin == "schedule", seg.sigma, {(e.source, e.target, e.weight) for e in seg.sensing},
            {(e.source, e.target, e.weight) for e in seg.estimate}, seg.sensing_outage, seg.estimate_outage)
    got = (True, update.sigma, set(update.sensing), set(update.estimate), update.sensing_outage,
           update.estimate_outage)
    if got != want:
        names = ("origin", "sigma", "G_A edges", "G_B edges", "G_A outage", "G_B outage")
        return "; ".join(f"{n} {g!r} instead of {w!r}" for n, g, w in zip(names, got, want) if g != w)[:300]
    # Announced a horizon at a time: until may come before the segment's end, never after it.
    if seg.until_ns >= 0 and not update.from_ns < update.until_ns <= seg.until_ns:
        return f"valid_until_ns {update.until_ns} is outside ({update.from_ns}, {seg.until_ns}]"
    if seg.until_ns < 0 and not (update.until_ns < 0 or update.until_ns > update.from_ns):
        return f"valid_until_ns {update.until_ns} is not after {update.from_ns}"
    return None


def topology_from_update(update: TopologyUpdate) -> Topology:
    return Topology(update.from_ns, update.until_ns, tuple(Edge(*e) for e in update.sensing),
                    tuple(Edge(*e) for e in update.estimate))
