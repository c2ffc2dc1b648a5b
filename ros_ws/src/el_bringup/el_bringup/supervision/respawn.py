"""Starting nodes, and starting them again when they die (the restart budget and back-off)."""
from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path

from el_bringup.deployment.hosts import HostNetwork
from el_bringup.nodes import RECORDER, NodeSpec
from el_bringup.supervision.processes import NodeProcesses, profile_without_shared_memory
from el_bringup.supervision.timeline import Timeline
from el_experiment.run_dir import RunDir
from el_msgs_shim.runtime import EXIT_WILL_NOT_RECOVER

RESPAWN_TRIES = 3        # restarts per node, at most
RESPAWN_BACKOFF_S = 0.5  # before the first restart; doubled before each next one


def note_torn_down(names: set[str]) -> set[str]:
    """Say once of each node that it left by its teardown alarm (it had written everything)."""
    for name in sorted(names):
        print(f"warning: {name} hung in its DDS teardown after writing its report; it left by its "
              f"teardown alarm (nothing is lost)", file=sys.stderr, flush=True)
    return names


def death_text(rc: int | None) -> str:
    if rc is not None and rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


class Respawner:
    """Starts the nodes that may be restarted again when they die, with a back-off."""

    def __init__(self, names: set[str], specs: dict[str, NodeSpec], procs: NodeProcesses,
                 net: HostNetwork | None, timeline: Timeline, say: Callable[..., None], info: dict,
                 out: Path) -> None:
        self.names, self.specs, self.procs, self.net = names, specs, procs, net
        self.timeline, self.say, self.info, self.out = timeline, say, info, out
        self.restarts: dict[str, int] = {}
        self.repairs: dict[str, int] = {}  # node -> how often it was started again after a pause
        self.due: dict[str, float] = {}   # node -> monotonic time of its restart

    def handles(self, name: str) -> bool:
        """Whether ``name`` is restarted: a respawned node with tries left that did not say it
        would fail the same way again (EXIT_WILL_NOT_RECOVER)."""
        rc = self.procs.children[name].returncode
        return (name in self.names and self.restarts.get(name, 0) < RESPAWN_TRIES
                and rc != EXIT_WILL_NOT_RECOVER)

    def died(self, name: str, sim_s: float | None, counted: bool = True) -> None:
        """Schedule ``name``'s restart; ``counted``: its own failure (the launcher's own kills, a
        deployment's events and a fault storm, are not)."""
        n = self.restarts.get(name, 0) + 1
        if counted:
            self.restarts[name] = n
        delay = RESPAWN_BACKOFF_S * 2 ** (n - 1)
        self.due[name] = time.monotonic() + delay
        rc = self.procs.children[name].returncode
        at = f" at t = {sim_s:.3f} s" if sim_s is not None else ""
        self.say(f"  restart: {name} died ({death_text(rc)}){at}; starting it again in {delay:g} s "
                 + (f"(restart {n} of at most {RESPAWN_TRIES})" if counted else "(killed by the launcher: not "
                    "counted against its tries)"))
        self.timeline.event("died", name, sim_s, exit_code=rc)
        # Until it is started again, run.json names no pid for it: the dead one is nobody's.
        write_run_info(self.out, self.info, self.procs, gone=set(self.due))

    def repair(self, name: str, sim_s: float | None, stopped_s: float) -> None:
        """Start ``name`` again because it was stopped past its discovery lease (el_bringup.supervision.pauses),
        whether or not it is one the run respawns: not counted against its tries."""
        self.say(f"  repair: {name} was stopped for {stopped_s:.1f} s, longer than its discovery lease, and may "
                 f"have come back cut off from a peer: starting it again from its journal")
        self.timeline.event("repair", name, sim_s, stopped_s=round(stopped_s, 3))
        self.repairs[name] = self.repairs.get(name, 0) + 1
        self.procs.kill(name)
        self.died(name, sim_s, counted=False)

    def poll(self, sim_s: float | None) -> None:
        for name, when in list(self.due.items()):
            if time.monotonic() >= when:
                del self.due[name]
                start_nodes(self.procs, [self._restarted_spec(name)], self.net, restart=True)
                self.timeline.event("restart", name, sim_s, restart=self.restarts.get(name, 0))
                self.say(f"  restart: {name} started again (pid {self.procs.children[name].pid})")
                write_run_info(self.out, self.info, self.procs, gone=set(self.due))

    def _restarted_spec(self, name: str) -> NodeSpec:
        """Realtime: a node started again after t = 0 is given the run's epoch, so that it need
        not hear /el/start from a leader that may itself be down, or finished."""
        spec = self.specs[name]
        epoch = self.info.get("start_wall_ns")
        if not epoch or "start_wall_ns" not in spec.params:
            return spec
        return replace(spec, params={**spec.params, "start_wall_ns": int(epoch)})

    @property
    def pending(self) -> set[str]:
        return set(self.due)


def write_run_info(out: Path, info: dict, procs: NodeProcesses, gone: Iterable[str] = ()) -> None:
    """DIR/run.json with the live nodes' pids (``gone``: dead, waiting to be started again)."""
    info["pids"] = {n: p.pid for n, p in procs.children.items() if n not in set(gone)}
    RunDir(out).write_run_info(info)


def start_nodes(procs: NodeProcesses, specs: list[NodeSpec], net: HostNetwork | None,
                 restart: bool = False) -> None:
    for spec in specs:
        env = dict(procs.env)
        if spec.name == RECORDER and "ROS_DISCOVERY_SERVER" in procs.env:
            # A discovery server tells a client only of the topics it uses itself; the recorder
            # finds its topics by scanning the graph, so it must see all of it, as a super client
            # (what ros2cli and rosbag2 need with a discovery server too).
            env["ROS_SUPER_CLIENT"] = "TRUE"
        if restart:
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile_without_shared_memory(
                Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]), RunDir(procs.out).profile("fastdds_restarted")))
        procs.start(spec, prefix=net.command_prefix(spec.name) if net else (), env=env, append_log=restart)
