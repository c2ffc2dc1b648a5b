"""Hosts of a deployed run on one machine: Linux network namespaces joined by a bridge, with the
links impaired, cut and counted.

Layout of the run on ROS_DOMAIN_ID D (every name carries the project's prefix ``el-``):

* ``el-dD--bridge``: a namespace holding only the bridge ``br0``; it has no address, so it is a
  plain switch;
* ``el-dD-HOST`` for each host: ``lo`` and ``eth0``, the host's end of a veth pair whose other end
  (``pN``) is a port of the bridge; address 10.231.D.(10+N)/24; a multicast route on eth0 so DDS
  discovery reaches the other hosts.

Nothing is added to the machine's own namespace: both ends of each veth are created in the run's
namespaces, no address, route, NAT or forwarding is set up towards any other interface, so the
run's packets cannot leave its bridge. Removing the namespaces removes every link with them.

Per host, nftables (table ``inet el``) counts RTPS packets sent and received on eth0, drops the
share ``loss_percent`` at random (numgen) and everything during a partition; delay and jitter go
through the user-space stage :mod:`el_bringup.deployment.delay_stage` (NFQUEUE, via iptables: this kernel's
nftables has no queue statement); ``rate_mbit`` is a tbf qdisc on both ends of the veth. The
machine's kernel has no netem (``tc qdisc add ... netem``: "Specified qdisc kind is unknown").
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from el_bringup.launch_basics import DOMAIN_LOCK_DIR, LaunchError, die_with_parent
from el_experiment.deployment import Deployment, Host

PREFIX = "el-d"
NAMESPACE = re.compile(r"^el-d(\d+)-(-bridge|[a-z][a-z0-9_]*)$")
SUBNET = "10.231.{domain}.0/24"
DISCOVERY_SERVER_PORT = 11811
RTPS_MAGIC = "0x52545053"  # "RTPS": the first four bytes of every RTPS message, after the UDP header
STAGE_READY_S = 10.0
PACKAGES = {"nft": "nftables", "iptables": "iptables"}


class HostsUnavailable(LaunchError):
    """Network namespaces cannot be made here (no CAP_NET_ADMIN, or a tool is missing)."""


def _run(cmd: list[str], stdin: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, input=stdin, capture_output=True, text=True, timeout=30)
    if check and p.returncode != 0:
        raise LaunchError(f"{' '.join(cmd)}: {(p.stderr or p.stdout).strip().splitlines()[-1:] or ['failed']}")
    return p


def unavailable_reason(impaired: bool = True) -> str | None:
    """Why namespaces (and, when ``impaired``, nftables/iptables) cannot be used here, or None."""
    if shutil.which("ip") is None:
        return "deployed runs need iproute2's 'ip' command (Debian package iproute2)"
    if os.geteuid() != 0:
        return "deployed runs make network namespaces, which needs root (CAP_NET_ADMIN); run as root"
    probe = f"{PREFIX}probe-{os.getpid()}"
    p = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if p.returncode != 0:
        return f"cannot make a network namespace here ({p.stderr.strip() or 'ip netns add failed'}): no CAP_NET_ADMIN"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    for tool, package in PACKAGES.items():
        if shutil.which(tool) is None:
            return f"deployed runs count and impair the links with {tool} (Debian package {package}); install it"
    return None


def namespaces() -> list[str]:
    """Every network namespace of this project on the machine."""
    p = _run(["ip", "-j", "netns", "list"], check=False)
    try:
        names = [e["name"] for e in json.loads(p.stdout or "[]")]
    except (ValueError, KeyError, TypeError):
        names = [line.split()[0] for line in p.stdout.splitlines() if line.strip()]
    return [n for n in names if NAMESPACE.match(n)]


def domain_in_use(domain: int) -> bool:
    """Whether a live run holds the domain's lease (see processes.DomainLease)."""
    try:
        fh = open(DOMAIN_LOCK_DIR / f"{domain}.lock", "a")  # noqa: SIM115 - closed below, after the lock test
    except OSError:
        return False
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        fh.close()
    return False


def remove_leftovers(own_domain: int | None = None) -> list[str]:
    """Remove the namespaces of runs that are gone (a launcher killed by SIGKILL cannot clean up).

    A run's namespaces carry its domain id, and a live run holds that domain's lease, so a
    namespace whose domain is not leased (or is ``own_domain``, leased by the caller before it
    made anything) belongs to no running run. Returns the names removed.
    """
    removed = []
    for ns in namespaces():
        m = NAMESPACE.match(ns)
        if m is None:
            continue
        domain = int(m.group(1))
        if domain == own_domain or not domain_in_use(domain):
            _kill_inside(ns)
            if _run(["ip", "netns", "del", ns], check=False).returncode == 0:
                removed.append(ns)
    return removed


def _kill_inside(ns: str) -> None:
    # Left by a launcher that died: its nodes got SIGTERM from the kernel, but a namespace cannot
    # go while a process holds it.
    pids = _run(["ip", "netns", "pids", ns], check=False).stdout.split()
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, ValueError, PermissionError):
            os.kill(int(pid), signal.SIGKILL)


@dataclass
class _HostState:
    host: Host
    index: int
    ns: str
    address: str
    stage: subprocess.Popen | None = None
    stage_log: Path | None = None
    partitioned: bool = False


class HostNetwork:
    """The namespaces, links and impairments of one deployed run; a context manager that removes
    everything it made on exit, whatever happened."""

    def __init__(self, deployment: Deployment, domain_id: int, logs: Path) -> None:
        self.deployment, self.domain_id, self.logs = deployment, domain_id, logs
        self.bridge_ns = f"{PREFIX}{domain_id}--bridge"
        self.hosts: dict[str, _HostState] = {}
        for n, h in enumerate(deployment.hosts):
            self.hosts[h.name] = _HostState(h, n, f"{PREFIX}{domain_id}-{h.name}", f"10.231.{domain_id}.{10 + n}")
        self.subnet = SUBNET.format(domain=domain_id)
        self._made: list[str] = []
        self._server: subprocess.Popen | None = None

    # -- making and removing -------------------------------------------------------------------

    def __enter__(self) -> HostNetwork:
        try:
            self.create()
        except BaseException:
            self.destroy()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.destroy()

    def _ns(self, ns: str, *cmd: str, stdin: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
        return _run(["ip", "netns", "exec", ns, *cmd], stdin=stdin, check=check)

    def create(self) -> None:
        _run(["ip", "netns", "add", self.bridge_ns])
        self._made.append(self.bridge_ns)
        b = ["ip", "-n", self.bridge_ns]
        _run([*b, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0"])
        _run([*b, "link", "set", "br0", "up"])
        for st in self.hosts.values():
            _run(["ip", "netns", "add", st.ns])
            self._made.append(st.ns)
            port = f"p{st.index}"
            h = ["ip", "-n", st.ns]
            _run([*b, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", st.ns])
            _run([*b, "link", "set", port, "master", "br0", "up"])
            _run([*h, "link", "set", "lo", "up"])
            _run([*h, "addr", "add", f"{st.address}/24", "dev", "eth0"])
            _run([*h, "link", "set", "eth0", "up"])
            # DDS discovery is multicast (239.255.0.1): without this route the host cannot send it.
            _run([*h, "route", "add", "224.0.0.0/4", "dev", "eth0"])
            self._nft(st)
            link = st.host.link
            if link.rate_mbit is not None:
                for cmd in (h, b):
                    dev = "eth0" if cmd is h else port
                    _run([*cmd, "link", "set", dev, "txqueuelen", "1000"])
                    _run(["tc", *(["-n", st.ns] if cmd is h else ["-n", self.bridge_ns]), "qdisc", "add", "dev", dev,
                          "root", "tbf", "rate", f"{link.rate_mbit}mbit", "burst", "64kb", "latency", "100ms"])
            if link.delayed:
                self._start_stage(st)

    def _nft(self, st: _HostState) -> None:
        """Counters, random loss and the (empty) partition chains of one host, in each direction.

        Output: count what the host's nodes sent, then cut (partition), then lose. Input: cut,
        lose, then count what reached the host's nodes. Delay (NFQUEUE, priority 0) comes last.
        """
        loss = round(st.host.link.loss_percent * 100)  # in 1/10000

        def lose(iface: str, direction: str) -> str:
            if not loss:
                return ""
            return f'{iface} "eth0" numgen random mod 10000 < {loss} counter name "lost_{direction}" drop'
        rules = f"""
table inet el {{
  counter rtps_sent {{}}
  counter rtps_received {{}}
  counter cut_out {{}}
  counter cut_in {{}}
  counter lost_out {{}}
  counter lost_in {{}}
  chain count_out {{
    type filter hook output priority -40; policy accept;
    oifname "eth0" udp length > 11 @th,64,32 {RTPS_MAGIC} counter name "rtps_sent"
  }}
  chain cut_out_chain {{
    type filter hook output priority -30; policy accept;
  }}
  chain lose_out {{
    type filter hook output priority -20; policy accept;
    {lose("oifname", "out")}
  }}
  chain cut_in_chain {{
    type filter hook input priority -30; policy accept;
  }}
  chain lose_in {{
    type filter hook input priority -20; policy accept;
    {lose("iifname", "in")}
  }}
  chain count_in {{
    type filter hook input priority -10; policy accept;
    iifname "eth0" udp length > 11 @th,64,32 {RTPS_MAGIC} counter name "rtps_received"
  }}
}}
"""
        self._ns(st.ns, "nft", "-f", "-", stdin=rules)

    def _start_stage(self, st: _HostState) -> None:
        link = st.host.link
        st.stage_log = self.logs / f"delay_stage_{st.host.name}.log"
        fh = open(st.stage_log, "w")  # noqa: SIM115 - the stage process writes to it for the run
        st.stage = subprocess.Popen(
            ["ip", "netns", "exec", st.ns, sys.executable, "-m", "el_bringup.deployment.delay_stage", "--queue", "0",
             "--delay-ms", repr(link.delay_ms), "--jitter-ms", repr(link.jitter_ms),
             "--seed", str(self.deployment.seed * 1000 + st.index)],
            stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=die_with_parent,
            env=_with_own_package(os.environ))
        fh.close()
        deadline = time.monotonic() + STAGE_READY_S
        while "ready" not in st.stage_log.read_text():
            if st.stage.poll() is not None or time.monotonic() > deadline:
                raise LaunchError(f"the delay stage of host {st.host.name} did not start: "
                                  f"{st.stage_log.read_text().strip()[-300:] or 'no output'}")
            time.sleep(0.02)
        # Only now: a queue nobody reads drops every packet.
        for chain, flag in (("OUTPUT", "-o"), ("INPUT", "-i")):
            self._ns(st.ns, "iptables", "-A", chain, flag, "eth0", "-j", "NFQUEUE", "--queue-num", "0")

    def start_discovery_server(self) -> None:
        """Fast DDS's discovery server (the ``fast-discovery-server`` of the rclpy wheels) on the
        deployment's server host; every node then finds the others through it."""
        exe = Path(sys.executable).parent / "fast-discovery-server"
        if not exe.exists():
            found = shutil.which("fast-discovery-server")
            if found is None:
                raise LaunchError("discovery: server needs Fast DDS's fast-discovery-server, which is not installed")
            exe = Path(found)
        host = self.deployment.server_host
        assert host is not None   # the deployment's loader requires it for discovery: server
        log = self.logs / "discovery_server.log"
        env = dict(os.environ)
        # The wheels' binaries find Fast DDS and its tinyxml2 beside the Python packages.
        libs = [str(Path(sys.prefix) / "lib"), *(str(p) for p in (Path(sysconfig.get_paths()["purelib"])).glob(
            "ros_fastrtps*.libs"))]
        inherited = [env["LD_LIBRARY_PATH"]] if env.get("LD_LIBRARY_PATH") else []
        env["LD_LIBRARY_PATH"] = os.pathsep.join(libs + inherited)
        with open(log, "w") as fh:
            self._server = subprocess.Popen(
                ["ip", "netns", "exec", self.hosts[host].ns, str(exe), "-i", "0", "-l", self.address(host),
                 "-p", str(DISCOVERY_SERVER_PORT)],
                stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=die_with_parent, env=env)
        time.sleep(0.5)
        if self._server.poll() is not None:
            raise LaunchError(f"the discovery server on {host} exited: {log.read_text().strip()[-300:]}")

    def destroy(self) -> None:
        """Stop the delay stages and the discovery server, and remove every namespace this run made
        (their links go with them)."""
        self.stop_stages()
        _end(self._server)
        for ns in reversed(self._made):
            _kill_inside(ns)
            _run(["ip", "netns", "del", ns], check=False)
        self._made.clear()

    # -- using -----------------------------------------------------------------------------------

    def command_prefix(self, node: str) -> list[str]:
        """What runs a command on the host of ``node`` (a node the deployment does not place,
        the launcher's event publisher, on the recorder's host, else the first)."""
        try:
            host = self.deployment.host_of(node)
        except KeyError:
            try:
                host = self.deployment.host_of("recorder")
            except KeyError:
                host = self.deployment.hosts[0]
        return ["ip", "netns", "exec", self.hosts[host.name].ns]

    def address(self, host: str) -> str:
        return self.hosts[host].address

    def discovery_server(self) -> str | None:
        """``ADDRESS:PORT`` of the discovery server, or None for multicast discovery."""
        host = self.deployment.server_host
        if self.deployment.discovery != "server" or host is None:
            return None
        return f"{self.address(host)}:{DISCOVERY_SERVER_PORT}"

    def partition(self, host: str, cut: bool) -> None:
        """Cut the host off its link (every packet in and out dropped), or reconnect it."""
        st = self.hosts[host]
        if cut == st.partitioned:
            return
        if cut:
            self._ns(st.ns, "nft", "-f", "-", stdin=(
                'add rule inet el cut_out_chain oifname "eth0" counter name "cut_out" drop\n'
                'add rule inet el cut_in_chain iifname "eth0" counter name "cut_in" drop\n'))
        else:
            self._ns(st.ns, "nft", "-f", "-",
                     stdin="flush chain inet el cut_out_chain\nflush chain inet el cut_in_chain\n")
        st.partitioned = cut

    def counters(self) -> dict:
        """Per host: the link's bytes and packets each way (the veth's own counters), RTPS packets
        sent and received, and packets dropped by the loss impairment and by partitions."""
        out = {}
        for name, st in self.hosts.items():
            entry: dict[str, Any] = {"namespace": st.ns, "address": st.address, "link": {}, "rtps": {},
                                     "dropped": {}}
            p = _run(["ip", "-n", st.ns, "-s", "-j", "link", "show", "eth0"], check=False)
            try:
                stats = json.loads(p.stdout)[0]["stats64"]
                entry["link"] = {"tx_bytes": stats["tx"]["bytes"], "tx_packets": stats["tx"]["packets"],
                                 "rx_bytes": stats["rx"]["bytes"], "rx_packets": stats["rx"]["packets"]}
            except (ValueError, KeyError, IndexError, TypeError):
                pass
            p = self._ns(st.ns, "nft", "-j", "list", "counters", "table", "inet", "el", check=False)
            try:
                for item in json.loads(p.stdout)["nftables"]:
                    c = item.get("counter")
                    if c:
                        if c["name"].startswith("rtps_"):
                            entry["rtps"][c["name"][5:] + "_packets"] = c["packets"]
                        else:
                            entry["dropped"][c["name"]] = c["packets"]
            except (ValueError, KeyError, TypeError):
                pass
            if st.stage_log is not None:
                entry["delay_stage"] = _last_json(st.stage_log)
            entry["impairment"] = {"delay_ms": st.host.link.delay_ms, "jitter_ms": st.host.link.jitter_ms,
                                   "loss_percent": st.host.link.loss_percent, "rate_mbit": st.host.link.rate_mbit}
            out[name] = entry
        return out

    def stop_stages(self) -> None:
        """Stop the delay stages (each releases what it holds and writes its counters)."""
        for st in self.hosts.values():
            _end(st.stage)


def _end(proc: subprocess.Popen | None) -> None:
    """SIGTERM a helper process of the run, SIGKILL it after 5 s, and reap it."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _with_own_package(env) -> dict:
    """``env`` with this package importable (a test may have put it on sys.path only)."""
    env = dict(env)
    here = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = here + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _last_json(path: Path) -> dict | None:
    try:
        for line in reversed(path.read_text().splitlines()):
            if line.startswith("{"):
                return json.loads(line)
    except (OSError, ValueError):
        pass
    return None
