"""Deployment files: which host runs which node, each host's link, discovery, and timed events.

A deployment places the nodes of a run on hosts (on one machine: Linux network namespaces,
joined by a bridge; see ``el_bringup.hosts``) and impairs each host's link. See
deployments/three_hosts.yaml for the format; README.md documents every field. Every error names
the file, the field (as a dotted path) and the reason, and is a :class:`DeploymentError`.

Impairments apply to both directions of a host's link, as a netem on both ends of a cable would:
a message between two impaired hosts crosses two links (a 5 ms link on each side: 10 ms).
Events happen at a simulated time; a partition lasts ``for_s`` seconds of wall time (in lockstep
simulated time stands still while the partition holds, so its length could not be simulated time).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Optional

from el_experiment.yamlfile import parse_yaml, read_text

MAX_DEPLOYMENT_BYTES = 100_000
MAX_HOSTS = 64          # a /24 per run, and two cores to share
MAX_DELAY_MS = 10_000.0
MAX_PARTITION_S = 600.0
DISCOVERY_MODES = ("multicast", "server")
EVENT_KINDS = ("partition", "kill")
HOST_NAME = re.compile(r"^[a-z][a-z0-9_]{0,15}$")
TOP_KEYS = {"name", "description", "hosts", "agent_hosts", "discovery", "events", "seed", "respawn"}
HOST_KEYS = {"nodes", "link"}
LINK_KEYS = {"delay_ms", "jitter_ms", "loss_percent", "rate_mbit"}
AGENT_HOSTS_KEYS = {"count", "link"}
EVENT_KEYS = {"at_s", "partition", "for_s", "kill"}


class DeploymentError(ValueError):
    """A deployment file is malformed; the message names the file, the field and the reason."""

    def __init__(self, source: str, field: str, reason: str) -> None:
        super().__init__(f"{source}: {field}: {reason}")
        self.source, self.field, self.reason = source, field, reason


@dataclass(frozen=True)
class Link:
    """Impairments of one host's link, applied in each direction.

    Parameters
    ----------
    delay_ms, jitter_ms
        Every packet is held ``delay_ms`` plus a uniform draw in [-jitter_ms, jitter_ms] [ms]
        (never less than zero); jitter reorders packets, as it does on a real link.
    loss_percent
        Share of packets dropped at random [%].
    rate_mbit
        Bandwidth limit [Mbit/s]; None: the veth's own rate.
    """

    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss_percent: float = 0.0
    rate_mbit: Optional[float] = None

    @property
    def delayed(self) -> bool:
        return self.delay_ms > 0 or self.jitter_ms > 0

    @property
    def impaired(self) -> bool:
        return self.delayed or self.loss_percent > 0 or self.rate_mbit is not None


@dataclass(frozen=True)
class Host:
    """One host: its name, the nodes it runs, its link."""

    name: str
    nodes: tuple[str, ...]
    link: Link = Link()


@dataclass(frozen=True)
class Event:
    """Something done to the run at simulated time ``at_s`` [s].

    ``kind`` is ``partition`` (``target`` a host, cut off for ``for_s`` seconds of wall time)
    or ``kill`` (``target`` a node, SIGKILLed).
    """

    at_s: float
    kind: str
    target: str
    for_s: Optional[float] = None


@dataclass(frozen=True)
class Deployment:
    """Where every node of a run runs, and what happens to the network."""

    name: str
    source: str
    hosts: tuple[Host, ...]
    discovery: str = "multicast"
    server_host: Optional[str] = None
    events: tuple[Event, ...] = ()
    seed: int = 0
    respawn: tuple[str, ...] = ()   # nodes the launcher starts again when they die; ("all",) for all

    def host_of(self, node: str) -> Host:
        for h in self.hosts:
            if node in h.nodes:
                return h
        raise KeyError(node)

    @property
    def impaired(self) -> bool:
        return any(h.link.impaired for h in self.hosts)


def _fail(source: str, where: str, reason: str) -> DeploymentError:
    return DeploymentError(source, where, reason)


def _mapping(source: str, value: Any, where: str, allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise _fail(source, where, f"must be a mapping, got {type(value).__name__}")
    unknown = sorted(set(map(str, value)) - allowed)
    if unknown:
        raise _fail(source, f"{where}.{unknown[0]}" if where else unknown[0],
                    f"unknown key (allowed: {', '.join(sorted(allowed))})")
    return value


def _number(source: str, value: Any, where: str, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
        raise _fail(source, where, f"must be a number, got {value!r}")
    x = float(value)
    if x < lo or (lo_open and x == lo):
        raise _fail(source, where, f"must be {'greater than' if lo_open else 'at least'} {lo:g}, got {value!r}")
    if x > hi:
        raise _fail(source, where, f"must be at most {hi:g}, got {value!r}")
    return x


def _link(source: str, value: Any, where: str) -> Link:
    if value is None:
        return Link()
    v = _mapping(source, value, where, LINK_KEYS)
    rate = v.get("rate_mbit")
    return Link(delay_ms=_number(source, v.get("delay_ms", 0), f"{where}.delay_ms", 0, MAX_DELAY_MS),
                jitter_ms=_number(source, v.get("jitter_ms", 0), f"{where}.jitter_ms", 0, MAX_DELAY_MS),
                loss_percent=_number(source, v.get("loss_percent", 0), f"{where}.loss_percent", 0, 100),
                rate_mbit=None if rate is None else _number(source, rate, f"{where}.rate_mbit", 0, 100_000, True))


def parse_deployment(data: Any, source: str, nodes: Iterable[str], agent_nodes: Iterable[str],
                     duration_s: float, default_name: str = "deployment") -> Deployment:
    """Check a parsed deployment against the run it is for.

    Parameters
    ----------
    nodes
        Every node of the run (leader, topology_manager, recorder when recording, agent_<i>).
    agent_nodes
        The agents among them, in the order the ``agent_hosts`` shorthand spreads them.
    duration_s
        The run's length [s]; no event may come after it.
    """
    nodes = list(nodes)
    agents = [a for a in agent_nodes]
    d = _mapping(source, data if data is not None else {}, "", TOP_KEYS)
    hosts: dict[str, list[str]] = {}
    links: dict[str, Link] = {}
    placed: dict[str, str] = {}

    def place(node: str, host: str, where: str) -> None:
        if node not in nodes:
            if node == "recorder":
                return  # a deployment may place the recorder of runs that record; this one does not
            raise _fail(source, where, f"unknown node {node!r} (this run has {', '.join(nodes)})")
        if node in placed:
            raise _fail(source, where, f"node {node} is on two hosts, {placed[node]} and {host}")
        placed[node] = host
        hosts[host].append(node)

    raw_hosts = d.get("hosts", {})
    if not isinstance(raw_hosts, dict):
        raise _fail(source, "hosts", f"must be a mapping of host names, got {type(raw_hosts).__name__}")
    for name, spec in raw_hosts.items():
        where = f"hosts.{name}"
        if not isinstance(name, str) or not HOST_NAME.match(name):
            raise _fail(source, where, "a host name is a lower-case letter and up to 15 of a-z, 0-9, _")
        spec = _mapping(source, spec if spec is not None else {}, where, HOST_KEYS)
        hosts[name], links[name] = [], _link(source, spec.get("link"), f"{where}.link")
        listed = spec.get("nodes", [])
        if not isinstance(listed, list) or not all(isinstance(n, str) for n in listed):
            raise _fail(source, f"{where}.nodes", f"must be a list of node names, got {listed!r}")
        for k, node in enumerate(listed):
            place(node, name, f"{where}.nodes[{k}]")
    if "agent_hosts" in d:
        ah = _mapping(source, d["agent_hosts"], "agent_hosts", AGENT_HOSTS_KEYS)
        count = ah.get("count", "each")
        rest = [a for a in agents if a not in placed]
        if count == "each":
            names = [f"host{a.rsplit('_', 1)[-1]}" for a in rest]
        elif isinstance(count, int) and not isinstance(count, bool) and 1 <= count <= MAX_HOSTS:
            names = [f"agents{n + 1}" for n in range(min(count, max(len(rest), 1)))]
        else:
            raise _fail(source, "agent_hosts.count", f"must be 'each' or an integer in 1..{MAX_HOSTS}, got {count!r}")
        link = _link(source, ah.get("link"), "agent_hosts.link")
        for name in names:
            if name in hosts:
                raise _fail(source, "agent_hosts", f"host {name} is also listed under hosts")
            hosts[name], links[name] = [], link
        for k, a in enumerate(rest):
            place(a, names[k % len(names)], "agent_hosts")
    missing = [n for n in nodes if n not in placed]
    if missing:
        raise _fail(source, "hosts", f"node {missing[0]} is on no host" + (
            f" (nor are {', '.join(missing[1:])})" if len(missing) > 1 else ""))
    if len(hosts) > MAX_HOSTS:
        raise _fail(source, "hosts", f"{len(hosts)} hosts; at most {MAX_HOSTS}")
    empty = [h for h, ns in hosts.items() if not ns]
    if empty:
        raise _fail(source, f"hosts.{empty[0]}", "runs no node")

    discovery, server_host = "multicast", None
    raw_disc = d.get("discovery", "multicast")
    if isinstance(raw_disc, dict):
        raw_disc = _mapping(source, raw_disc, "discovery", {"server"})
        server_host = raw_disc.get("server")
        if server_host not in hosts:
            raise _fail(source, "discovery.server", f"unknown host {server_host!r} (hosts: {', '.join(hosts)})")
        discovery = "server"
    elif raw_disc != "multicast":
        raise _fail(source, "discovery", f"must be 'multicast' or {{server: HOST}}, got {raw_disc!r}")

    events = []
    raw_events = d.get("events", [])
    if not isinstance(raw_events, list):
        raise _fail(source, "events", f"must be a list, got {type(raw_events).__name__}")
    for k, ev in enumerate(raw_events):
        where = f"events[{k}]"
        if isinstance(ev, dict) and "restart" in ev:
            raise _fail(source, f"{where}.restart", "there is no restart event: kill the node and list it under "
                        "respawn (the launcher starts it again and it resumes)")
        ev = _mapping(source, ev, where, EVENT_KEYS)
        if "at_s" not in ev:
            raise _fail(source, f"{where}.at_s", "required key is missing")
        at = _number(source, ev["at_s"], f"{where}.at_s", 0, float("inf"))
        if at > duration_s:
            raise _fail(source, f"{where}.at_s", f"{at:g} s is past the run's end ({duration_s:g} s)")
        kinds = [kind for kind in EVENT_KINDS if kind in ev]
        if len(kinds) != 1:
            raise _fail(source, where, f"needs exactly one of {', '.join(EVENT_KINDS)}")
        kind, target = kinds[0], ev[kinds[0]]
        if kind == "partition":
            if target not in hosts:
                raise _fail(source, f"{where}.partition", f"unknown host {target!r} (hosts: {', '.join(hosts)})")
            if "for_s" not in ev:
                raise _fail(source, f"{where}.for_s", "a partition needs its length (wall-clock seconds)")
            events.append(Event(at, kind, target, _number(source, ev["for_s"], f"{where}.for_s", 0, MAX_PARTITION_S,
                                                          lo_open=True)))
        else:
            if target not in placed:
                raise _fail(source, f"{where}.kill", f"unknown node {target!r} (this run has {', '.join(nodes)})")
            if "for_s" in ev:
                raise _fail(source, f"{where}.for_s", "only a partition has a length")
            events.append(Event(at, kind, target))
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(source, "seed", f"must be a non-negative integer, got {seed!r}")
    respawn = d.get("respawn", [])
    if respawn == "all":
        respawn = ["all"]
    if not isinstance(respawn, list) or not all(isinstance(n, str) for n in respawn):
        raise _fail(source, "respawn", f"must be 'all' or a list of node names, got {respawn!r}")
    for n in respawn:
        if n != "all" and n not in nodes:
            raise _fail(source, "respawn", f"{n!r} is not a node of this run ({', '.join(nodes)})")
    name = d.get("name", default_name)
    if not isinstance(name, str) or not re.match(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$", name):
        raise _fail(source, "name", f"must be a short name of letters, digits, '_', '.', '-', got {name!r}")
    return Deployment(name=name, source=source,
                      hosts=tuple(Host(h, tuple(ns), links[h]) for h, ns in hosts.items()),
                      discovery=discovery, server_host=server_host,
                      events=tuple(sorted(events, key=lambda e: e.at_s)), seed=seed, respawn=tuple(respawn))


def load_deployment(path: str | Path, nodes: Iterable[str], agent_nodes: Iterable[str],
                    duration_s: float) -> Deployment:
    """Read and check a deployment file for a run of ``nodes``; raises :class:`DeploymentError`."""
    path = Path(path)
    source = str(path)
    fail = lambda reason: DeploymentError(source, "(file)", reason)  # noqa: E731
    data = parse_yaml(read_text(path, MAX_DEPLOYMENT_BYTES, fail), MAX_DEPLOYMENT_BYTES, fail)
    return parse_deployment(data, source, nodes, agent_nodes, duration_s, default_name=path.stem)


def spread(n_hosts: int, nodes: Iterable[str], agent_nodes: Iterable[str]) -> Deployment:
    """``--hosts N``: the leader, topology manager and recorder on host ``control``, the agents
    spread over N more hosts, no impairment."""
    nodes = list(nodes)
    agents = list(agent_nodes)
    if not 1 <= n_hosts <= MAX_HOSTS - 1:
        raise DeploymentError("--hosts", "N", f"must be in 1..{MAX_HOSTS - 1}, got {n_hosts}")
    data = {"hosts": {"control": {"nodes": [n for n in nodes if n not in agents]}},
            "agent_hosts": {"count": n_hosts}}
    return parse_deployment(data, "--hosts", nodes, agents, float("inf"), default_name=f"{n_hosts}_hosts")
