"""Deployment files: which host runs which node, each host's link, discovery, and timed events.

A deployment places the nodes of a run on hosts (on one machine: Linux network namespaces,
joined by a bridge; see ``el_bringup.deployment.hosts``) and impairs each host's link. Hosts that name
``ssh: USER@ADDRESS`` are real machines instead: the launcher starts each one's share of the run
there over OpenSSH (``el_bringup.deployment.remote``); such a deployment has no links nor events. See
deployments/three_hosts.yaml for the format; docs/user-guide.md documents every field. Every error names
the file, the field (as a dotted path) and the reason, and is a :class:`DeploymentError`.

Impairments apply to both directions of a host's link, as a netem on both ends of a cable would:
a message between two impaired hosts crosses two links (a 5 ms link on each side: 10 ms).
Events happen at a simulated time; a partition lasts ``for_s`` seconds of wall time (in lockstep
simulated time stands still while the partition holds, so its length could not be simulated time).
"""
from __future__ import annotations

import random
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from el_experiment.fields import Fields, FileError
from el_experiment.yamlfile import parse_yaml, read_text

MAX_DEPLOYMENT_BYTES = 100_000
MAX_HOSTS = 64          # a /24 per run, and two cores to share
MAX_DELAY_MS = 10_000.0
MAX_PARTITION_S = 600.0
DISCOVERY_MODES = ("multicast", "server")
EVENT_KINDS = ("partition", "kill")
HOST_NAME = re.compile(r"^[a-z][a-z0-9_]{0,15}$")
TOP_KEYS = {"name", "description", "hosts", "agent_hosts", "discovery", "events", "seed", "respawn"}
HOST_KEYS = {"nodes", "link", "ssh", "path", "out", "interface"}
SSH_TARGET = re.compile(r"^[A-Za-z0-9._][A-Za-z0-9._-]{0,31}@[A-Za-z0-9][A-Za-z0-9.:_-]{0,252}$")
INTERFACE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,14}$")
LINK_KEYS = {"delay_ms", "jitter_ms", "loss_percent", "rate_mbit"}
AGENT_HOSTS_KEYS = {"count", "link"}
EVENT_KEYS = {"at_s", "partition", "for_s", "kill"}


class DeploymentError(FileError):
    """A deployment file is malformed; the message names the file, the field and the reason."""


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
    rate_mbit: float | None = None

    @property
    def delayed(self) -> bool:
        return self.delay_ms > 0 or self.jitter_ms > 0

    @property
    def impaired(self) -> bool:
        return self.delayed or self.loss_percent > 0 or self.rate_mbit is not None


@dataclass(frozen=True)
class Host:
    """One host: its name, the nodes it runs, its link; for a real machine reached over ssh,
    ``ssh`` (USER@ADDRESS, or USER@ALIAS of the user's ssh config), the project's ``path`` there
    and the run directory ``out`` there (None: the same path as here, and PATH/runs/<run>), and
    the network ``interface`` its nodes may use (None: any)."""

    name: str
    nodes: tuple[str, ...]
    link: Link = Link()
    ssh: str | None = None
    path: str | None = None
    out: str | None = None
    interface: str | None = None


@dataclass(frozen=True)
class Event:
    """Something done to the run at simulated time ``at_s`` [s].

    ``kind`` is ``partition`` (``target`` a host, cut off for ``for_s`` seconds of wall time)
    or ``kill`` (``target`` a node, SIGKILLed).
    """

    at_s: float
    kind: str
    target: str
    for_s: float | None = None


def fault_storm(victims: Iterable[str], duration_s: float, period_s: float, seed: int = 0,
                group: int = 1) -> tuple[Event, ...]:
    """The kills of a fault storm: every ``period_s`` [s] of simulated time before ``duration_s``,
    ``group`` distinct nodes drawn at random (seeded by ``seed``) from ``victims`` are killed at
    once (events of the same time)."""
    pool = sorted(victims)
    if not 1 <= group <= len(pool):
        raise ValueError(f"a fault group of {group} nodes: must be 1 to {len(pool)} (the nodes that can be killed)")
    rng = random.Random(seed)
    times = [k * period_s for k in range(1, int(duration_s / period_s) + 1) if k * period_s < duration_s - 1e-9]
    draw = (lambda: [rng.choice(pool)]) if group == 1 else (lambda: sorted(rng.sample(pool, group)))
    return tuple(Event(t, "kill", name) for t in times for name in draw())


@dataclass(frozen=True)
class Deployment:
    """Where every node of a run runs, and what happens to the network."""

    name: str
    source: str
    hosts: tuple[Host, ...]
    discovery: str = "multicast"
    server_host: str | None = None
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

    @property
    def remote(self) -> bool:
        """Its hosts are real machines reached over ssh (el_bringup.deployment.remote)."""
        return any(h.ssh for h in self.hosts)


def _link(c: Fields, value: Any, where: str) -> Link:
    if value is None:
        return Link()
    v = c.mapping(value, where, LINK_KEYS)
    rate = v.get("rate_mbit")
    return Link(delay_ms=c.bounded(v.get("delay_ms", 0), f"{where}.delay_ms", 0, MAX_DELAY_MS),
                jitter_ms=c.bounded(v.get("jitter_ms", 0), f"{where}.jitter_ms", 0, MAX_DELAY_MS),
                loss_percent=c.bounded(v.get("loss_percent", 0), f"{where}.loss_percent", 0, 100),
                rate_mbit=None if rate is None else c.bounded(rate, f"{where}.rate_mbit", 0, 100_000, True))


class _Placement:
    """Hosts, their links and the node each runs, as the deployment is read."""

    def __init__(self, c: Fields, nodes: list[str]) -> None:
        self.c, self.nodes = c, nodes
        self.hosts: dict[str, list[str]] = {}
        self.links: dict[str, Link] = {}
        self.placed: dict[str, str] = {}
        self.machines: dict[str, dict[str, str | None]] = {}   # per host: ssh, path, out, interface

    def add_host(self, name: str, link: Link) -> None:
        self.hosts[name], self.links[name] = [], link

    def place(self, node: str, host: str, where: str) -> None:
        if node not in self.nodes:
            if node == "recorder":
                return  # a deployment may place the recorder of runs that record; this one does not
            raise self.c.fail(where, f"unknown node {node!r} (this run has {', '.join(self.nodes)})")
        if node in self.placed:
            raise self.c.fail(where, f"node {node} is on two hosts, {self.placed[node]} and {host}")
        self.placed[node] = host
        self.hosts[host].append(node)

    def check_complete(self) -> None:
        c = self.c
        missing = [n for n in self.nodes if n not in self.placed]
        if missing:
            raise c.fail("hosts", f"node {missing[0]} is on no host" + (
                f" (nor are {', '.join(missing[1:])})" if len(missing) > 1 else ""))
        if len(self.hosts) > MAX_HOSTS:
            raise c.fail("hosts", f"{len(self.hosts)} hosts; at most {MAX_HOSTS}")
        empty = [h for h, ns in self.hosts.items() if not ns]
        if empty:
            raise c.fail(f"hosts.{empty[0]}", "runs no node")


def _machine(c: Fields, spec: dict, where: str) -> dict[str, str | None]:
    """A host's ssh target, project path, run directory and interface (each None when not given)."""
    out: dict[str, str | None] = {}
    for key, rule, what in (("ssh", SSH_TARGET, "USER@ADDRESS"), ("interface", INTERFACE_NAME, "a network interface "
                                                                   "name")):
        value = spec.get(key)
        if value is not None and (not isinstance(value, str) or not rule.match(value)):
            raise c.fail(f"{where}.{key}", f"must be {what}, got {value!r}")
        out[key] = value
    for key in ("path", "out"):
        value = spec.get(key)
        if value is not None and (not isinstance(value, str) or not value.startswith("/") or "\n" in value):
            raise c.fail(f"{where}.{key}", f"must be an absolute path, got {value!r}")
        out[key] = value
    if out["ssh"] is None and any(out[k] for k in ("path", "out")):
        raise c.fail(where, "path and out are for a host reached over ssh: give its ssh: USER@ADDRESS")
    return out


def _check_remote(c: Fields, d: dict, at: _Placement) -> bool:
    """A deployment of real machines: every host has ssh, and nothing needs a namespace."""
    remote = [h for h, m in at.machines.items() if m["ssh"]]
    if not remote:
        return False
    local = [h for h in at.hosts if h not in remote]
    if local:
        raise c.fail(f"hosts.{local[0]}", "has no ssh: while other hosts do (a deployment is all real machines "
                     "reached over ssh, or all hosts emulated here)")
    for h in remote:
        if at.links[h].impaired:
            raise c.fail(f"hosts.{h}.link", "a real machine's link is the real network: no impairment can be set")
    for key in ("agent_hosts", "events"):
        if d.get(key):
            raise c.fail(key, "not for real machines reached over ssh (emulated hosts only)")
    if d.get("discovery", "multicast") != "multicast":
        raise c.fail("discovery", "real machines discover by multicast here (a discovery server goes in the run "
                     "file: scripts/el run-file --discovery-server)")
    return True


def _read_hosts(c: Fields, raw: Any, at: _Placement) -> None:
    if not isinstance(raw, dict):
        raise c.fail("hosts", f"must be a mapping of host names, got {type(raw).__name__}")
    for name, spec in raw.items():
        where = f"hosts.{name}"
        if not isinstance(name, str) or not HOST_NAME.match(name):
            raise c.fail(where, "a host name is a lower-case letter and up to 15 of a-z, 0-9, _")
        spec = c.mapping(spec if spec is not None else {}, where, HOST_KEYS)
        at.add_host(name, _link(c, spec.get("link"), f"{where}.link"))
        at.machines[name] = _machine(c, spec, where)
        for k, node in enumerate(c.names(spec.get("nodes", []), f"{where}.nodes", "node names")):
            at.place(node, name, f"{where}.nodes[{k}]")


def _read_agent_hosts(c: Fields, raw: Any, agents: list[str], at: _Placement) -> None:
    """The ``agent_hosts`` shorthand: the agents not placed yet, one host each or spread over ``count``."""
    ah = c.mapping(raw, "agent_hosts", AGENT_HOSTS_KEYS)
    count = ah.get("count", "each")
    rest = [a for a in agents if a not in at.placed]
    if count == "each":
        names = [f"host{a.rsplit('_', 1)[-1]}" for a in rest]
    elif isinstance(count, int) and not isinstance(count, bool) and 1 <= count <= MAX_HOSTS:
        names = [f"agents{n + 1}" for n in range(min(count, max(len(rest), 1)))]
    else:
        raise c.fail("agent_hosts.count", f"must be 'each' or an integer in 1..{MAX_HOSTS}, got {count!r}")
    link = _link(c, ah.get("link"), "agent_hosts.link")
    for name in names:
        if name in at.hosts:
            raise c.fail("agent_hosts", f"host {name} is also listed under hosts")
        at.add_host(name, link)
    for k, a in enumerate(rest):
        at.place(a, names[k % len(names)], "agent_hosts")


def _read_discovery(c: Fields, raw: Any, hosts: dict[str, list[str]]) -> tuple[str, str | None]:
    """(discovery mode, the discovery server's host or None)."""
    if isinstance(raw, dict):
        server = c.mapping(raw, "discovery", {"server"}).get("server")
        if server not in hosts:
            raise c.fail("discovery.server", f"unknown host {server!r} (hosts: {', '.join(hosts)})")
        return "server", server
    if raw != "multicast":
        raise c.fail("discovery", f"must be 'multicast' or {{server: HOST}}, got {raw!r}")
    return "multicast", None


def _read_event(c: Fields, ev: Any, where: str, at: _Placement, duration_s: float) -> Event:
    if isinstance(ev, dict) and "restart" in ev:
        raise c.fail(f"{where}.restart", "there is no restart event: kill the node and list it under "
                     "respawn (the launcher starts it again and it resumes)")
    ev = c.mapping(ev, where, EVENT_KEYS, required={"at_s"})
    t = c.bounded(ev["at_s"], f"{where}.at_s", 0, float("inf"))
    if t > duration_s:
        raise c.fail(f"{where}.at_s", f"{t:g} s is past the run's end ({duration_s:g} s)")
    kinds = [kind for kind in EVENT_KINDS if kind in ev]
    if len(kinds) != 1:
        raise c.fail(where, f"needs exactly one of {', '.join(EVENT_KINDS)}")
    kind, target = kinds[0], ev[kinds[0]]
    if kind == "partition":
        if target not in at.hosts:
            raise c.fail(f"{where}.partition", f"unknown host {target!r} (hosts: {', '.join(at.hosts)})")
        if "for_s" not in ev:
            raise c.fail(f"{where}.for_s", "a partition needs its length (wall-clock seconds)")
        return Event(t, kind, target, c.bounded(ev["for_s"], f"{where}.for_s", 0, MAX_PARTITION_S, low_open=True))
    if target not in at.placed:
        raise c.fail(f"{where}.kill", f"unknown node {target!r} (this run has {', '.join(at.nodes)})")
    if "for_s" in ev:
        raise c.fail(f"{where}.for_s", "only a partition has a length")
    return Event(t, kind, target)


def _read_respawn(c: Fields, raw: Any, nodes: list[str]) -> list[str]:
    respawn = ["all"] if raw == "all" else raw
    if not isinstance(respawn, list) or not all(isinstance(n, str) for n in respawn):
        raise c.fail("respawn", f"must be 'all' or a list of node names, got {raw!r}")
    for n in respawn:
        if n != "all" and n not in nodes:
            raise c.fail("respawn", f"{n!r} is not a node of this run ({', '.join(nodes)})")
    return respawn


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
    c = Fields(source, DeploymentError)
    nodes = list(nodes)
    d = c.mapping(data if data is not None else {}, "", TOP_KEYS)
    at = _Placement(c, nodes)
    _read_hosts(c, d.get("hosts", {}), at)
    if "agent_hosts" in d:
        _read_agent_hosts(c, d["agent_hosts"], list(agent_nodes), at)
    at.check_complete()
    _check_remote(c, d, at)
    discovery, server_host = _read_discovery(c, d.get("discovery", "multicast"), at.hosts)
    raw_events = d.get("events", [])
    if not isinstance(raw_events, list):
        raise c.fail("events", f"must be a list, got {type(raw_events).__name__}")
    events = [_read_event(c, ev, f"events[{k}]", at, duration_s) for k, ev in enumerate(raw_events)]
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise c.fail("seed", f"must be a non-negative integer, got {seed!r}")
    respawn = _read_respawn(c, d.get("respawn", []), nodes)
    name = d.get("name", default_name)
    if not isinstance(name, str) or not re.match(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$", name):
        raise c.fail("name", f"must be a short name of letters, digits, '_', '.', '-', got {name!r}")
    return Deployment(name=name, source=source,
                      hosts=tuple(Host(h, tuple(ns), at.links[h], **at.machines.get(h, {}))
                                  for h, ns in at.hosts.items()),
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
