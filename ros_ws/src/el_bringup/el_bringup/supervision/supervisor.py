"""The supervisor of one launcher's nodes: it starts them, watches them and stops them.

A run passes through named phases; the first is a function, the others methods of :class:`Supervisor`:

1. ``prepare`` (el_bringup.supervision.preparation): check the run directory and the bag, choose
   the nodes, their Fast DDS profile and the domain (a lease no other run on this machine can
   take), make the run's key;
2. ``start``: make a deployment's hosts, start every node, write DIR/run.json;
3. ``supervise``: until the agents have finished, restart what may be restarted, fire the
   deployment's events, follow simulated time (the slowest agent's progress file) and stop the
   run when it stalls or a node fails;
4. ``finish``: let the recorder write the bag's end, check every node's exit, measure start-up
   and the steady real-time factor;
5. ``close`` (always): stop what still runs, remove the hosts, write DIR/timeline.json, release
   the domain.

Everything the loop decides on is in :class:`Watch`, one object, not in local variables."""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from el_bringup.deployment.hosts import HostNetwork, HostsUnavailable, remove_leftovers
from el_bringup.nodes import (
    EVENTS,
    HELPERS,
    RECORDER,
    UNPACED,
    WATCH_WRITE_S,
    events_spec,
)
from el_bringup.progress import Progress
from el_bringup.supervision.options import LaunchSummary, RunOptions
from el_bringup.supervision.pauses import PauseWatch
from el_bringup.supervision.preparation import Prepared, prepare
from el_bringup.supervision.processes import (
    LaunchError,
)
from el_bringup.supervision.respawn import Respawner, death_text, note_torn_down, start_nodes, write_run_info
from el_bringup.supervision.run_state import (
    agent_times,
    elsewhere,
    full_disk,
    read_graph,
    realtime_epoch_ns,
    realtime_now_s,
    refuses_unauthenticated,
    slowest_progress,
    waiting_for_text,
    watch_progress,
)
from el_bringup.supervision.timeline import Events, Timeline
from el_experiment.deployment import Deployment, fault_storm
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario
from el_msgs_shim.conventions import (
    RECORDER_STOP_GRACE_S,
    RESUBSCRIBE_AFTER_S,
    STOP_ACK_TIMEOUT_S,
)
from el_msgs_shim.runtime import TEARDOWN_ALARM_S

COMPLETE_EXIT_GRACE_S = 15.0  # a node still running this long after the last step is stopped, and named
MIN_FREE_BAG_BYTES = 50 * 1024 * 1024
POLL_S = 0.1  # the supervision loop's period [s]
# SIGINT, then SIGTERM after this long, then SIGKILL: a recorder asked to stop keeps recording
# until the others have left, for at most its grace, then closes the bag; SIGTERM sooner would
# restart its grace, and SIGKILL would cut the bag's end off [s].
STOP_TIMEOUTS = (RECORDER_STOP_GRACE_S + 4.0, 3.0)
# Lockstep: a node stopped past its lease is started again once the run, after it continued, has
# not moved for this long: its peers' re-subscriptions have had their chance [s].
REPAIR_AFTER_S = RESUBSCRIBE_AFTER_S + 2.0
REPAIR_TRIES = 3     # a node is started again after pauses at most this often: repairs never feed on themselves
REPAIR_AT_ONCE_MAX = 4 * (os.cpu_count() or 1)   # nodes the launcher may start again at once after its own stop
LOST_AFTER_S = 3.0  # a split run: another machine's node gone this long before the end is lost [s]


def lost_named_within_s(lease_s: float) -> float:
    """The longest time [s] from the death of another machine's launcher (or of the machine, or
    its link) until this launcher names that machine's nodes as lost, for a participant lease of
    ``lease_s`` [s] (the run's Fast DDS profile, leaseDuration).

    Each node first finishes, as on any SIGTERM: its last samples acknowledged (at most
    STOP_ACK_TIMEOUT_S), its DDS teardown (at most TEARDOWN_ALARM_S). DDS forgets it at once on
    that clean exit, or after its lease when nothing of it is left to say goodbye; the watch sees
    that within WATCH_WRITE_S, and the node must stay gone for LOST_AFTER_S.
    """
    return STOP_ACK_TIMEOUT_S + TEARDOWN_ALARM_S + lease_s + WATCH_WRITE_S + LOST_AFTER_S


__all__ = ["HostsUnavailable", "LaunchError", "Supervisor", "launch", "lost_named_within_s"]


WAIT_REPORT_S = 5.0  # simulated time standing still this long: say what the run waits for


@dataclass
class Watch:
    """What the supervision loop knows between two of its polls."""

    changed_at: float                          # monotonic time simulated time last moved [s]
    progress: float | None = None           # simulated time of the slowest agent [s]
    said_waiting: bool = False                 # the "has not moved" warning was given for this pause
    first_moving: tuple[float, float] | None = None  # (wall, simulated) when start-up was over
    torn_down: set[str] = field(default_factory=set)    # left by the teardown alarm after their report
    died: dict[str, float | None] = field(default_factory=dict)  # realtime: gone for good, at t
    said_starved: bool = False                         # the "machine is overloaded" warning was given
    lost: set[str] = field(default_factory=set)        # a split run: other machines' nodes gone from the graph
    gone_since: dict[str, float] = field(default_factory=dict)   # ... and since when (monotonic) [s]


class Supervisor:
    """Runs one launcher's share of a scenario: its nodes, from start to exit (module docstring)."""

    def __init__(self, sc: Scenario, out: Path, options: RunOptions, prepared: Prepared,
                 say: Callable[..., None]) -> None:
        self.sc, self.out, self.options, self.say = sc, Path(out), options, say
        self.dep = options.deployment
        p = prepared
        self.specs, self.split, self.lease, self.env = p.specs, p.split, p.lease, p.env
        self.start_of_run, self.procs, self.t0 = p.start_of_run, p.procs, p.t0
        self.timeline, self.info = p.timeline, p.info
        self.interrupted = False
        self.net = HostNetwork(self.dep, self.lease.domain_id, RunDir(out).logs) if self.dep is not None else None
        self.events = (Events(self.dep.events, self.net, self.procs, self.timeline, say)
                       if self.dep is not None else None)
        self.killed: dict[str, float | None] = self.events.killed if self.events is not None else {}
        self.respawner = Respawner(self._respawned(), {s.name: s for s in self.specs}, self.procs, self.net,
                                   self.timeline, say, self.info, self.out)
        self.watch = Watch(changed_at=time.monotonic())
        self.pauses = PauseWatch(p.participant_lease_s)
        self.progress = Progress(f"{sc.name}: {options.mode} run", sc.duration_s, "s simulated",
                                 enabled=not options.quiet, stream=sys.stdout)

    def _respawned(self) -> set[str]:
        """The nodes started again when they die: --respawn's, the deployment's, all with a fault storm."""
        respawn = set(self.options.respawn) | set(self.dep.respawn if self.dep is not None else ())
        if self.options.fault_storm_s:
            respawn.add("all")
        return {s.name for s in self.specs} - set(HELPERS) if "all" in respawn else respawn

    def run(self) -> LaunchSummary:
        """Every phase after the first in order; :class:`LaunchError` when the run fails."""
        old_int = signal.signal(signal.SIGINT, self._on_signal)
        old_term = signal.signal(signal.SIGTERM, self._on_signal)
        # The terminal or the ssh session that started it is gone (el_bringup.deployment.remote): as Ctrl-C.
        old_hup = signal.signal(signal.SIGHUP, self._on_signal)
        try:
            self.start()
            if not self.supervise():
                self.progress.close()
                self.say("interrupted: stopping every node (each sends its last samples first)")
                self.procs.stop(timeouts=STOP_TIMEOUTS)
                return LaunchSummary(True, self.lease.domain_id, time.monotonic() - self.t0, killed=dict(self.killed))
            return self.finish()
        finally:
            self.close()
            self._end_start()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
            signal.signal(signal.SIGHUP, old_hup)

    def _on_signal(self, signum, frame) -> None:
        self.interrupted = True
        if signum == signal.SIGHUP:
            # Nobody reads the terminal any more, and writing to it would fail: say the rest to nobody.
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            os.close(devnull)

    def _end_start(self) -> None:
        """DIR/run.json says the start is over: a launcher started again into DIR begins a new one
        (only a launcher that never got here, killed or its machine down, leaves a start to rejoin)."""
        self.info["ended"] = True
        try:
            if RunDir(self.out).run_info.exists():
                write_run_info(self.out, self.info, self.procs)
        except OSError:
            pass   # a full disk: the run's own error is the one to show; its start stays open to rejoin

    # -- phase 2 -------------------------------------------------------------------------------
    def start(self) -> None:
        """A deployment's hosts, then every node; DIR/run.json names them."""
        if self.dep is not None:
            self._make_hosts(self.dep)
        rejoined = self.start_of_run.rejoined
        if not rejoined:
            # Of an earlier run into this directory: nothing to resume from, no epoch to keep.
            for old in RunDir(self.out).resumable():
                old.unlink(missing_ok=True)
        start_nodes(self.procs, self.specs, self.net, restart=rejoined)
        write_run_info(self.out, self.info, self.procs)
        if self.options.fault_storm_s:
            self._add_fault_storm(self.options.fault_storm_s, self.options.fault_seed, self.options.fault_group)
        self.watch.changed_at = time.monotonic()

    def _add_fault_storm(self, period_s: float, seed: int, group: int) -> None:
        """Kill events every ``period_s`` simulated seconds, each of ``group`` nodes drawn at
        random (el_experiment.deployment.fault_storm)."""
        victims = [s.name for s in self.specs if s.name not in HELPERS]
        try:
            storm = fault_storm(victims, self.sc.duration_s, period_s, seed, group)
        except ValueError as exc:
            raise LaunchError(f"--fault-group: {exc}") from None
        if self.events is None:
            self.events = Events(storm, self.net, self.procs, self.timeline, self.say)
            self.killed = self.events.killed
        else:
            self.events.pending = sorted(self.events.pending + list(storm), key=lambda e: e.at_s)
        what = "one" if group == 1 else f"{group} at once"
        self.say(f"  fault storm: {len(storm)} kills, {what} every {period_s:g} s of simulated time (seed {seed})")

    def _make_hosts(self, dep: Deployment) -> None:
        gone = remove_leftovers(self.lease.domain_id)
        if gone:
            self.say(f"  removed {len(gone)} network namespaces of runs that are gone: {', '.join(gone)}")
        net = self.net
        assert net is not None
        net.create()
        server = net.discovery_server()
        if server:
            self.env["ROS_DISCOVERY_SERVER"] = server
            net.start_discovery_server()
        self.say(f"  hosts on {net.subnet}: " + "; ".join(
            f"{h.name} {net.address(h.name)} ({', '.join(h.nodes)})" for h in dep.hosts)
            + (f"; discovery server {server}" if server else "; multicast discovery"))
        self.info["namespace"] = net.command_prefix(EVENTS)[-1]
        self.info["discovery_server"] = server
        # On the recorder's host (the first when there is none), beside the launcher's log.
        self.specs = [*self.specs, events_spec(self.out)]

    # -- phase 3 -------------------------------------------------------------------------------
    def supervise(self) -> bool:
        """Poll until every node but the recorder has finished; False when interrupted."""
        procs, w = self.procs, self.watch
        # A machine of a split run waits for its own recorder too: nobody else here would.
        unpaced = HELPERS if self.split else UNPACED
        while not procs.all_done(but=unpaced) or self.respawner.pending - {RECORDER}:
            if self.interrupted:
                return False
            self.respawner.poll(w.progress)
            self._restart_killed()
            w.torn_down |= note_torn_down(procs.left_by_teardown_signal() - w.torn_down)
            self._handle_failure()
            self._repair_pauses()
            self._note_start()
            if self._follow_progress():
                break
            time.sleep(POLL_S)
        return True

    def _repair_pauses(self) -> None:
        """Name each pause past the lease; in lockstep, start the paused nodes again once the run
        has stood still for REPAIR_AFTER_S since the last of them continued (their peers'
        re-subscriptions came to nothing)."""
        procs, w = self.procs, self.watch
        live = {n: p.pid for n, p in procs.children.items()
                if n not in HELPERS and n not in self.respawner.pending and p.poll() is None}
        new = self.pauses.poll(live)
        if len(new) > REPAIR_AT_ONCE_MAX and set(new) == set(live):
            # The launcher itself stood still as long: its machine, or its process group, stopped.
            # Starting every node of a big run again at once would starve the machine in turn.
            print(f"warning: the launcher was not scheduled for {max(new.values()):.1f} s (this machine, or its "
                  f"process group, stopped); {len(live)} nodes are too many to start again at once on "
                  f"{os.cpu_count()} cores: none is repaired (the run goes on, or ends at its stall timeout)",
                  file=sys.stderr, flush=True)
            for name in new:
                self.pauses.forget(name)
            new = {}
        for name, stopped_s in new.items():
            self.say(f"  pause: {name} was stopped for {stopped_s:.1f} s")
        self._note_starved()
        if self.options.mode != "lockstep" or not self.pauses.suspects or self.pauses.stopped:
            return
        # Start-up is no stall: a big run takes long to discover itself, and it stands still meanwhile.
        if w.first_moving is None or time.monotonic() - max(w.changed_at, self.pauses.continued_at) < REPAIR_AFTER_S:
            return
        for name in [n for n in self.pauses.suspects if n in live]:
            self.pauses.forget(name)
            if self.respawner.repairs.get(name, 0) >= REPAIR_TRIES:
                print(f"warning: {name} was stopped past its lease again, after {REPAIR_TRIES} repairs: not "
                      f"started again (the run goes on, or ends at its stall timeout)", file=sys.stderr, flush=True)
                continue
            self.respawner.repair(name, w.progress, self.pauses.suspects.get(name, 0.0))

    def _note_starved(self) -> None:
        """Say once that the launcher waited longer than a lease for a CPU: the machine is too
        busy for this run (it goes on, slowly), and no node is taken for stopped."""
        starved = self.pauses.starved_s
        if starved and not self.watch.said_starved:
            self.watch.said_starved = True
            print(f"warning: this machine is overloaded: the launcher waited {starved:.1f} s for a CPU between two "
                  f"looks at its {len(self.procs.children)} nodes ({os.cpu_count()} cores); the run goes on slowly, "
                  f"and a slow node is not taken for a stopped one", file=sys.stderr, flush=True)

    def _note_start(self) -> None:
        """Realtime: the wall-clock epoch of t = 0 into DIR/run.json, once the leader chose it."""
        if self.options.mode != "realtime" or "start_wall_ns" in self.info:
            return
        epoch = realtime_epoch_ns(self.out)
        if epoch is None:
            return
        self.info["start_wall_ns"] = epoch
        write_run_info(self.out, self.info, self.procs)

    def _note_clock(self) -> None:
        """Realtime over machines: this machine's clock against the leader's, as the watch
        estimated it (el_core.clock.OffsetEstimate), into DIR/run.json and one line."""
        try:
            doc = json.loads(RunDir(self.out).watch_clock.read_text())
            offset_ms, samples = float(doc["offset_ms"]), int(doc["samples"])
        except (OSError, ValueError, KeyError, TypeError):
            self.say("clock: no sample of the leader reached this machine: its clock's offset is not known")
            return
        self.info.update(clock_offset_ms=offset_ms, clock_offset_samples=samples)
        write_run_info(self.out, self.info, self.procs)
        self.say(f"clock: this machine's clock reads {offset_ms:+.3f} ms against the leader's (+: ahead; the "
                 f"smallest delay from stamp to arrival of {samples} leader samples, which also counts the "
                 f"smallest delivery delay)")

    def _restart_killed(self) -> None:
        """A node the deployment killed, and that may be restarted, is handed to the respawner."""
        for name in list(self.killed):
            if self.procs.children[name].poll() is not None and self.respawner.handles(name) \
                    and name not in self.respawner.pending:
                del self.killed[name]
                self.respawner.died(name, self.watch.progress, counted=False)

    def _handle_failure(self) -> None:
        """A node that failed: restart it, let a realtime run go on without it, or stop the run."""
        w, procs = self.watch, self.procs
        bad = procs.failed(but=set(self.killed) | self.respawner.pending | set(w.died) | w.torn_down)
        if bad is None:
            return
        if self.respawner.handles(bad):
            self.respawner.died(bad, w.progress)
        elif self.options.mode == "realtime" and bad not in UNPACED:
            # Real time goes on without it: the others run on and report its edges missing.
            w.died[bad] = w.progress
            at = w.progress if w.progress is not None else float("nan")
            print(f"warning: {bad} died ({death_text(procs.children[bad].returncode)}) at t = {at:.3f} s; the run goes "
                  f"on without it", file=sys.stderr, flush=True)
            self.timeline.event("died", bad, w.progress, exit_code=procs.children[bad].returncode)
        else:
            rc = procs.children[bad].returncode
            procs.stop()
            raise LaunchError(f"node {bad} died ({death_text(rc)})" + self._reason(bad)
                              + f"; last lines of {procs.logs[bad]}:\n{procs.tail(bad)}")

    def _reason(self, name: str) -> str:
        """": <what the node's log or the disk says went wrong>", or nothing."""
        reason = self.procs.error_line(name) or full_disk(self.out)
        return f": {reason}" if reason else ""

    def _follow_progress(self) -> bool:
        """Follow simulated time; True once the run is complete (a node that does not exit is
        stopped); raises when it has stalled."""
        w, sc, now = self.watch, self.sc, time.monotonic()
        progress = self._run_progress(set(self.killed) | set(w.died))
        self._note_lost()
        if progress is None:
            progress = w.progress  # not every agent has written yet: no news, not a change
        if self.events is not None and self.events.poll(self._event_time(progress)):
            w.changed_at = now
        complete = progress is not None and progress >= sc.duration_s - 1e-9
        if progress != w.progress:
            self._moved(progress)
        elif complete and now - w.changed_at > COMPLETE_EXIT_GRACE_S:
            self._stop_stuck()
            return True
        elif (self.events is not None and self.events.partitioned) or self.respawner.pending:
            w.changed_at = now  # a partition's pause is asked for, not a stall
        elif now - w.changed_at > self.options.stall_timeout_s:
            waiting = self._waiting()  # before the stop makes every node "gone"
            self.procs.stop()
            raise LaunchError(f"no progress for {self.options.stall_timeout_s:g} s; {waiting}; "
                              f"node logs are in {RunDir(self.out).logs}")
        elif now - w.changed_at > WAIT_REPORT_S and not w.said_waiting and not self.options.quiet and not complete:
            w.said_waiting = True
            print(f"warning: simulated time has not moved for {WAIT_REPORT_S:g} s: "
                  f"{self._waiting()}", file=sys.stderr, flush=True)
        return False

    def _event_time(self, progress: float | None) -> float | None:
        """Simulated time [s] the deployment's events follow: in realtime :func:`realtime_now_s`,
        in lockstep (or before the epoch is known) the progress."""
        if self.options.mode != "realtime" or not self.info.get("start_wall_ns"):
            return progress
        return realtime_now_s(self.info["start_wall_ns"], self.sc.duration_s)

    def _run_progress(self, but: set[str]) -> float | None:
        """Simulated time of the run: its slowest agent's here; a split run's machine without
        agents asks its watch (the run's progress as DDS says it)."""
        if not self.split:
            return slowest_progress(self.out, self.sc, but)
        here = [f"agent_{a.agent_id}" for a in self.sc.agents if f"agent_{a.agent_id}" in self.procs.children]
        if not here:
            return watch_progress(self.out, self.sc.duration_s)
        times = [t for n, t in agent_times(self.out, self.sc).items() if n in here and n not in but]
        known = [t for t in times if t is not None]
        return min(known) if known and len(known) == len(times) else None

    def _waiting(self) -> str:
        """What the run waits for: this machine's nodes, and in a split run the others'."""
        parts = [waiting_for_text(self.out, self.sc, self.procs, self.killed)]
        if self.pauses.stopped:
            parts.insert(0, f"stopped (SIGSTOP or a debugger): {', '.join(sorted(self.pauses.stopped))}")
        if self.split:
            parts.append(elsewhere(self.out, self.sc, set(self.procs.children), self.options.record))
            # Said only of a run that never started here: a stranger's messages are refused in any run.
            refusing = [] if self.watch.progress else [
                n for n in self.procs.children if refuses_unauthenticated(self.procs.logs.get(n))]
            if refusing:
                parts.insert(0, f"{', '.join(refusing)} refuse what the run's other nodes publish as not tagged "
                                f"with this run file's key: this machine's run file is not the run's")
        return "; ".join(p for p in parts if p)

    def _note_lost(self) -> None:
        """A split run: say once when nodes of other machines have left the graph before the run
        was over (for LOST_AFTER_S: at its end every node leaves, the slower a little later)."""
        if not self.split:
            return
        now, w = time.monotonic(), self.watch
        gone = set(read_graph(self.out).get("gone", ())) - set(self.procs.children)
        for name in gone:
            w.gone_since.setdefault(name, now)
        over = w.progress is not None and w.progress >= self.sc.duration_s - 1e-9
        new = sorted(n for n in gone - w.lost if now - w.gone_since[n] > LOST_AFTER_S and not over)
        if new:
            w.lost |= set(new)
            print(f"warning: {', '.join(new)} left the run's graph before its end: another machine's nodes (its "
                  f"launcher, or its link, is gone)", file=sys.stderr, flush=True)
            self.timeline.event("lost", ",".join(new), w.progress)

    def _moved(self, progress: float | None) -> None:
        w = self.watch
        w.progress, w.changed_at, w.said_waiting = progress, time.monotonic(), False
        self.timeline.moved(progress)
        wall = time.monotonic() - self.t0
        if w.first_moving is None and progress:
            w.first_moving = (wall, progress)
        if progress is not None:
            self.progress.update_to(progress)

    def _stop_stuck(self) -> None:
        """Every agent has finished; a node that does not exit is stopped, and named."""
        stuck = self.procs.running(but=UNPACED)
        if stuck:
            print(f"warning: the run is complete but {stuck} did not exit within "
                  f"{COMPLETE_EXIT_GRACE_S:g} s; stopping them", file=sys.stderr)
            self.procs.stop(stuck)
            # One that wrote its report had done its work and only its DDS teardown hung:
            # stopping it costs nothing recorded.
            self.watch.torn_down |= {n for n in stuck if self.procs.wrote_report(n)}

    # -- phase 4 -------------------------------------------------------------------------------
    def finish(self) -> LaunchSummary:
        """Let the recorder close the bag, check every exit, and measure the run."""
        procs, w = self.procs, self.watch
        wall = time.monotonic() - self.t0
        # The events node leaves after it has published every event and the recorder acknowledged them.
        procs.stop([n for n in HELPERS if n in procs.children])
        if self.split and self.options.mode == "realtime":
            self._note_clock()
        if RECORDER in procs.children:
            # It stops by itself once every publisher is gone and its queue is written.
            deadline = time.monotonic() + COMPLETE_EXIT_GRACE_S
            while time.monotonic() < deadline and procs.children[RECORDER].poll() is None and not self.interrupted:
                time.sleep(0.05)
        self.progress.close(complete=True)   # every agent has finished its steps
        w.torn_down |= note_torn_down(procs.left_by_teardown_signal() - w.torn_down)
        bad = procs.failed(but=set(self.killed) | set(w.died) | w.torn_down)
        if bad:
            raise LaunchError(f"node {bad} exited with code {procs.children[bad].returncode}" + self._reason(bad)
                              + f"; last lines:\n{procs.tail(bad)}")
        res = LaunchSummary(False, self.lease.domain_id, wall, killed=dict(self.killed),
                            restarts=dict(self.respawner.restarts), died=dict(w.died))
        if w.first_moving is not None and wall > w.first_moving[0]:
            res.startup_s = w.first_moving[0]
            res.steady_real_time_factor = (self.sc.duration_s - w.first_moving[1]) / (wall - w.first_moving[0])
        if self.net is not None and self.dep is not None:
            procs.stop()
            self.net.stop_stages()
            res.network = write_network(self.out, self.dep, self.net, self.timeline)
        return res

    # -- phase 5 -------------------------------------------------------------------------------
    def close(self) -> None:
        """Whatever happened: no node, host or lease outlives the run."""
        self.progress.close()
        try:
            self.procs.close(timeouts=STOP_TIMEOUTS)
            self.timeline.write()
            if self.net is not None:
                self.net.destroy()
        finally:
            self.lease.release()


def launch(sc: Scenario, out: Path, options: RunOptions = RunOptions()) -> LaunchSummary:
    """Start the scenario's nodes as separate processes and wait until they finish.

    With a deployment, first makes its hosts (:class:`el_bringup.deployment.hosts.HostNetwork`), starts each
    node on its host, fires its events, writes DIR/network.json (per-link counters) and removes
    every namespace at the end, whatever happened. Raises :class:`LaunchError` when the run cannot
    start, a node dies (other than by an event), or simulated time stalls; SIGINT and SIGTERM of
    this process stop every node and return with ``interrupted``.
    """
    say: Callable[..., None] = (lambda *a: None) if options.quiet else (lambda *a: print(*a, flush=True))
    return Supervisor(sc, out, options, prepare(sc, out, options, say), say).run()


def write_network(out: Path, dep: Deployment, net: HostNetwork, timeline: Timeline) -> dict:
    """DIR/network.json: the deployment, each host's link counters, the events."""
    doc: dict[str, Any] = {"deployment": dep.name, "source": dep.source, "subnet": net.subnet,
                           "discovery": dep.discovery,
           "discovery_server": net.discovery_server(), "hosts": net.counters(),
           "nodes": {n: h.name for h in dep.hosts for n in h.nodes}, "events": timeline.events,
           "links_carried_rtps": None}
    doc["links_carried_rtps"] = all(h["rtps"].get("sent_packets", 0) > 0 and h["rtps"].get("received_packets", 0) > 0
                                    for h in doc["hosts"].values())
    RunDir(out).network.write_text(json.dumps(doc, indent=1))
    return doc
