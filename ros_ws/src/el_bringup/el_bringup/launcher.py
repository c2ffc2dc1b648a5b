"""The Python launcher: one OS process per node, a private ROS domain, logs, and a clean stop.

``scripts/el run SCENARIO [--out DIR] [--mode lockstep|realtime] [--duration S] [--domain-id N]
[--nodes NAMES]``. Parameters of every node are written to DIR/params/<node>.yaml (the ROS 2
params-file format) and handed over with ``--ros-args --params-file``, so a run can be repeated
node by node by hand.
"""
from __future__ import annotations

import fcntl
import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import yaml

from el_bringup.scenario import Scenario, load_scenario

DOMAIN_LOCK_DIR = Path("/tmp/el-ros-domains")
FASTDDS_PROFILE = Path(__file__).resolve().parents[1] / "config" / "fastdds.xml"
SAFE_DOMAINS = range(1, 102)


class LaunchError(RuntimeError):
    """The run could not be started or a node failed."""


class DomainLease:
    """Holds an exclusive lock on a ROS_DOMAIN_ID for this process's lifetime, so concurrent runs
    and tests never share a domain. ``domain_id=None`` picks a free one at random."""

    def __init__(self, domain_id: Optional[int] = None) -> None:
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        candidates = [domain_id] if domain_id is not None else random.sample(list(SAFE_DOMAINS), len(SAFE_DOMAINS))
        for d in candidates:
            fh = open(DOMAIN_LOCK_DIR / f"{d}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                continue
            self.domain_id, self._fh = d, fh
            return
        raise LaunchError(f"no free ROS_DOMAIN_ID among {candidates[:5]}... (locks in {DOMAIN_LOCK_DIR})")

    def release(self) -> None:
        if self._fh:
            self._fh.close()
            self._fh = None


def ros_env(domain_id: int, network: bool = False) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if not network:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # A 50 ms heartbeat instead of 3 s, so that a node's wait for its last acknowledgements
    # ends in tens of ms (config/fastdds.xml says why); a user's own profile file wins.
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class NodeSpec:
    name: str
    module: str
    params: dict


def node_specs(sc: Scenario, mode: str, out: Path, start_wall_ns: int, record: bool) -> list[NodeSpec]:
    """Every node of the run with its parameters, derived from the scenario."""
    topo = sc.topology
    ids = sc.agent_ids
    extra = 1 if record else 0
    common = {"mode": mode, "scenario": str(Path(sc.source).resolve()), "duration_s": sc.duration_s,
              "start_wall_ns": start_wall_ns}
    specs = []
    if record:
        # First, so that its subscriptions exist when the others look for their subscribers.
        specs.append(NodeSpec("recorder", "el_recorder.recorder_node", dict(
            mode=mode, scenario=common["scenario"], duration_s=sc.duration_s, bag_dir=str(out / "bag"),
            agent_ids=list(ids),
            communication_period_s=sc.period_s, report_path=str(out / "reports" / "recorder.json"))))
    tr = sc.leader
    amps, freqs, phases, joints = [], [], [], []
    for j, comps in enumerate(tr.components):
        for c in comps:
            amps.append(c.amplitude), freqs.append(c.frequency), phases.append(c.phase), joints.append(j)
    specs.append(NodeSpec("leader", "el_leader.leader_node", dict(
        common, communication_period_s=sc.period_s, agent_ids=list(ids),
        # Every agent listens to the leader: in lockstep its samples pace every step.
        expected_subscribers=len(ids) + extra,
        expected_clock_subscribers=1 + extra, wait_for_recorder=record and mode == "lockstep",
        **{"trajectory.offset": list(tr.offset), "trajectory.amplitude": amps or [0.0],
           "trajectory.frequency": freqs or [0.0], "trajectory.phase": phases or [0.0],
           "trajectory.joint": joints or [0]},
        report_path=str(out / "reports" / "leader.json"))))
    from el_topology.topology_node import format_graph
    specs.append(NodeSpec("topology_manager", "el_topology.topology_node", dict(
        common, n_followers=len(ids), sensing_graphs=[format_graph(g) for g in topo.sensing],
        estimate_graphs=[format_graph(g) for g in topo.estimate], switch_period_s=topo.period_ns / 1e9,
        switch_order=list(topo.order), switch_start_s=topo.start_ns / 1e9,
        outages=[f"{o.family} {o.start_ns / 1e9!r} {o.end_ns / 1e9!r}" for o in topo.outages] or [""],
        expected_subscribers=len(ids) + extra, report_path=str(out / "reports" / "topology_manager.json"))))
    for a in sc.agents:
        i = a.agent_id
        sens = list(topo.possible_in_neighbours("sensing", i))
        est = list(topo.possible_in_neighbours("estimate", i))
        state_listeners = sum(1 for k in ids if i in topo.possible_in_neighbours("sensing", k))
        estimate_listeners = sum(1 for k in ids if i in topo.possible_in_neighbours("estimate", k))
        arm = a.arm
        c = sc.controller
        specs.append(NodeSpec(f"agent_{i}", "el_agent.agent_node", dict(
            common, agent_id=i, communication_period_s=sc.period_s, substeps=sc.substeps,
            mu=c.mu, eta=c.eta, beta=c.beta, epsilon=c.epsilon or 0.0,
            omega1=sc.observer.omega1, omega2=sc.observer.omega2,
            **{f"arm.{k}": float(getattr(arm, k)) for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2")},
            gravity=arm.g, q0=list(a.q0), dq0=list(a.dq0), r_hat0=list(a.r_hat0), v_hat0=list(a.v_hat0),
            **{"disturbance.amplitude": list(a.disturbance.amplitude),
               "disturbance.frequency": list(a.disturbance.frequency),
               "disturbance.phase": list(a.disturbance.phase)},
            n_followers=len(ids), sensing_sources=sens or [0], estimate_sources=est or [0],
            # The state topic is also read by the leader (lockstep pace, realtime start barrier);
            # both topics by the recorder.
            expected_state_subscribers=state_listeners + 1 + extra,
            expected_estimate_subscribers=estimate_listeners + extra,
            report_path=str(out / "reports" / f"agent_{i}.json"),
            samples_path=str(out / "samples" / f"agent_{i}.npz"))))
    return specs


def write_params(spec: NodeSpec, out: Path) -> Path:
    path = out / "params" / f"{spec.name}.yaml"
    path.write_text(yaml.safe_dump({spec.name: {"ros__parameters": spec.params}}, sort_keys=True))
    return path


def _die_with_parent() -> None:
    """In the child: get SIGTERM if the launcher dies, even by SIGKILL, so no node is left behind."""
    import ctypes
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class Launcher:
    """Starts the node processes, watches them, and stops every one of them."""

    def __init__(self, out: Path, env: dict) -> None:
        self.out, self.env = out, env
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def start(self, spec: NodeSpec) -> None:
        params = write_params(spec, self.out)
        log = self.out / "logs" / f"{spec.name}.log"
        self.logs[spec.name] = log
        fh = open(log, "w")
        cmd = [sys.executable, "-m", spec.module, "--ros-args", "-r", f"__node:={spec.name}",
               "--params-file", str(params)]
        # Own session: a terminal's Ctrl-C reaches the launcher only, which then stops the children in order.
        self.children[spec.name] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=self.env,
                                                    start_new_session=True, preexec_fn=_die_with_parent)
        fh.close()

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            return "\n".join(self.logs[name].read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    def failed(self) -> Optional[str]:
        for name, p in self.children.items():
            rc = p.poll()
            if rc is not None and rc != 0:
                return name
        return None

    def all_done(self, but=()) -> bool:
        return all(p.poll() is not None for n, p in self.children.items() if n not in but)

    def stop(self, names=None, timeouts=(5.0, 3.0)) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, each after its timeout; waits for every child."""
        targets = [self.children[n] for n in (names or self.children)]
        for sig, timeout in ((signal.SIGINT, timeouts[0]), (signal.SIGTERM, timeouts[1]), (signal.SIGKILL, 5.0)):
            alive = [p for p in targets if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    p.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)


def add_run_arguments(p) -> None:
    p.add_argument("scenario")
    p.add_argument("--out", help="run directory (default runs/<scenario>-<mode>-<date>-<time>, new for every run)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--duration", type=float, help="cut the scenario to S seconds")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: a free one)")
    p.add_argument("--nodes", help="comma-separated node names to start here (default: all)")
    p.add_argument("--network", action="store_true", help="let DDS discover beyond localhost")
    p.add_argument("--no-record", action="store_true", help="do not start the recorder")
    p.add_argument("--stall-timeout", type=float, default=60.0, help="fail if no progress for this long [s]")


def run(sc: Scenario, out: Path, mode: str = "lockstep", domain_id: Optional[int] = None,
        nodes: Optional[list[str]] = None, network: bool = False, record: bool = False,
        stall_timeout: float = 60.0, quiet: bool = False) -> dict:
    """Run the scenario as separate processes; returns a summary. Raises LaunchError on failure."""
    for sub in ("logs", "params", "reports", "samples"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    if record:
        _check_writable(out / "bag")
    lease = DomainLease(domain_id)
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    # Realtime t = 0 is chosen by the leader once every agent is matched (announced on /el/start).
    specs = node_specs(sc, mode, out, 0, record)
    if nodes:
        unknown = set(nodes) - {s.name for s in specs}
        if unknown:
            raise LaunchError(f"--nodes: unknown node(s) {sorted(unknown)}; this run has "
                              f"{[s.name for s in specs]}")
        specs = [s for s in specs if s.name in nodes]
    launcher = Launcher(out, ros_env(lease.domain_id, network))
    say(f"{sc.name}: {mode} run of {sc.duration_s:g} s on ROS_DOMAIN_ID={lease.domain_id} "
        f"({len(specs)} nodes) -> {out}")
    interrupted = False

    def on_sigint(signum, frame):
        nonlocal interrupted
        interrupted = True

    old = signal.signal(signal.SIGINT, on_sigint)
    old_term = signal.signal(signal.SIGTERM, on_sigint)
    t0 = time.monotonic()
    try:
        for spec in specs:
            launcher.start(spec)
        last_progress, last_change, last_print = None, time.monotonic(), 0.0
        first_moving = None  # (wall, simulated) when simulated time first moved: start-up is over
        tty = sys.stdout.isatty()
        while not launcher.all_done(but=("recorder",)):
            if interrupted:
                say("interrupted: stopping every node")
                launcher.stop()
                return {"interrupted": True, "domain_id": lease.domain_id}
            bad = launcher.failed()
            if bad:
                rc = launcher.children[bad].returncode
                launcher.stop()
                raise LaunchError(f"node {bad} died (exit code {rc}); last lines of {launcher.logs[bad]}:\n"
                                  f"{launcher.tail(bad)}")
            progress = _progress(out, sc)
            if progress != last_progress:
                last_progress, last_change = progress, time.monotonic()
                if first_moving is None and progress:
                    first_moving = (time.monotonic() - t0, progress)
                wall = time.monotonic() - t0
                # On a terminal one line that updates; in a log a line every 5 s.
                if progress is not None and not quiet and (tty or wall - last_print >= 5.0):
                    last_print = wall
                    print(f"{chr(13) if tty else ''}  t = {progress:7.3f} s of {sc.duration_s:g} "
                          f"(wall {wall:6.1f} s)", end="" if tty else "\n", flush=True)
            elif progress is not None and progress >= sc.duration_s - 1e-9 and \
                    time.monotonic() - last_change > 15.0:
                # Every agent has finished; a node that does not exit is stopped, and named.
                stuck = [n for n, p in launcher.children.items() if p.poll() is None and n != "recorder"]
                if stuck:
                    print(f"warning: the run is complete but {stuck} did not exit within 15 s; stopping them",
                          file=sys.stderr)
                    launcher.stop(stuck)
                break
            elif time.monotonic() - last_change > stall_timeout:
                launcher.stop()
                raise LaunchError(f"no progress for {stall_timeout:g} s; node logs are in {out / 'logs'}")
            time.sleep(0.1)
        wall = time.monotonic() - t0
        if "recorder" in launcher.children:
            # It stops by itself once every publisher is gone and its queue is written.
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline and launcher.children["recorder"].poll() is None and not interrupted:
                time.sleep(0.05)
        if not quiet and tty:
            print()
        bad = launcher.failed()
        if bad:
            raise LaunchError(f"node {bad} exited with code {launcher.children[bad].returncode}; last lines:\n"
                              f"{launcher.tail(bad)}")
        res = {"interrupted": False, "wall_s": wall, "domain_id": lease.domain_id}
        if first_moving is not None and wall > first_moving[0]:
            res["startup_s"] = first_moving[0]
            res["steady_real_time_factor"] = (sc.duration_s - first_moving[1]) / (wall - first_moving[0])
        return res
    finally:
        launcher.stop()
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
        lease.release()


def _check_writable(bag_dir: Path) -> None:
    """Refuse to start a recorded run whose bag cannot be written (before any node starts)."""
    import shutil
    try:
        if (bag_dir / "metadata.yaml").exists():
            raise LaunchError(f"{bag_dir} already holds a bag; choose another --out or remove it")
        bag_dir.mkdir(parents=True, exist_ok=True)
        probe = bag_dir / ".write-test"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as exc:
        raise LaunchError(f"cannot write the bag to {bag_dir}: {exc}") from exc
    free = shutil.disk_usage(bag_dir).free
    if free < 50 * 1024 * 1024:
        raise LaunchError(f"only {free // 1024} KiB free for the bag in {bag_dir}")


def message_shortfall(out: Path) -> dict:
    """Per topic: (published by the nodes, recorded in the bag), where the bag has fewer."""
    published: dict[str, int] = {}
    for path in sorted((out / "reports").glob("*.json")):
        if path.stem == "recorder":
            continue
        doc = json.loads(path.read_text())
        for topic, n in doc.get("published", {}).items():
            published[topic] = published.get(topic, 0) + n
    recorded = json.loads((out / "reports" / "recorder.json").read_text())["recorded"]
    return {t: (n, recorded.get(t, 0)) for t, n in sorted(published.items()) if n and recorded.get(t, 0) < n}


def _progress(out: Path, sc: Scenario) -> Optional[float]:
    """Simulated time reached by the slowest agent, from the agents' progress files."""
    ts = []
    for a in sc.agents:
        p = out / "samples" / f"agent_{a.agent_id}.progress"
        try:
            ts.append(float(p.read_text() or "nan"))
        except (OSError, ValueError):
            return None
    return min(ts) if ts else None


def collect_trajectories(sc: Scenario, out: Path):
    """The run's samples as the agents sent them (each agent's own record) plus the leader's formula."""
    import numpy as np
    from el_bringup.reference import Trajectories
    steps = sc.n_steps + 1
    traj = Trajectories.allocate(steps, len(sc.agents))
    traj.t[:] = np.arange(steps) * sc.period_s
    for col, a in enumerate(sc.agents):
        with np.load(out / "samples" / f"agent_{a.agent_id}.npz") as data:
            k = data["k"]
            for name in ("q", "dq", "effort", "r_hat", "v_hat"):
                getattr(traj, name)[k, col] = data[name]
    for row in range(steps):
        t = row * sc.period_s
        traj.q0[row], traj.dq0[row] = sc.leader.position(t), sc.leader.velocity(t)
    return traj


def main(args) -> int:
    from el_analysis.metrics import metrics
    from el_bringup.cli import ROOT, _scenario_path, baseline_summary, print_claims, write_metrics
    sc = load_scenario(_scenario_path(args.scenario))
    if args.duration:
        sc = sc.with_duration(args.duration)
    # The default directory is new for every run, so that no recording is ever overwritten.
    out = Path(args.out or ROOT / "runs" / f"{sc.name}-{args.mode}-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        res = run(sc, out, args.mode, args.domain_id, args.nodes.split(",") if args.nodes else None,
                  args.network, record=not args.no_record, stall_timeout=args.stall_timeout)
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if res["interrupted"]:
        return 130
    lost = {}
    if (out / "reports" / "recorder.json").exists() and not args.nodes:
        lost = message_shortfall(out)
        for topic, (sent, kept) in lost.items():
            print(f"error: the bag lost messages on {topic}: {sent} published, {kept} recorded", file=sys.stderr)
    if args.nodes:
        return 0
    traj = collect_trajectories(sc, out)
    doc = metrics(traj, sc, args.mode, baseline_summary(sc, out, args.mode))
    doc["wall_time_s"] = res["wall_s"]
    doc["real_time_factor"] = sc.duration_s / res["wall_s"]
    doc["realtime"] = _realtime_reports(sc, out) if args.mode == "realtime" else None
    write_metrics(doc, out)
    print(f"{sc.name}: {args.mode} run done in {res['wall_s']:.1f} s (real-time factor "
          f"{doc['real_time_factor']:.2f}) -> {out}/metrics.json")
    print_claims(doc, sc.expect_claims)
    return 1 if lost else 0


def _realtime_reports(sc: Scenario, out: Path) -> dict:
    rep = {}
    for a in sc.agents:
        try:
            rep[f"agent_{a.agent_id}"] = json.loads((out / "reports" / f"agent_{a.agent_id}.json").read_text())
        except (OSError, ValueError):
            pass
    return rep

