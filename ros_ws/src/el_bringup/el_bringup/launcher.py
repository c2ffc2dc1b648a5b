"""The launcher as a library: a run's nodes under a :class:`~el_bringup.supervision.supervisor.Supervisor`,
then what the run measured (messages lost, stray traffic, realtime rates, metrics).

``run(scenario, out, RunOptions(...))`` is what ``scripts/el run``, the demo and the benchmarks
call. Parameters of every node are written to DIR/params/<node>.yaml (the ROS 2 params-file
format) and handed over with ``--ros-args --params-file``, so a run can be repeated node by node
by hand.
"""
from __future__ import annotations

import contextlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from el_analysis.report import published_by_nodes
from el_bringup.nodes import RECORDER, TOPOLOGY
from el_bringup.project import locate
from el_bringup.supervision.options import MODES, LaunchSummary, RunOptions
from el_bringup.supervision.processes import LaunchError
from el_bringup.supervision.supervisor import HostsUnavailable, launch
from el_core.announcer import parse_request
from el_experiment.metrics import expected_claims_failed, metrics, write_metrics
from el_experiment.reference import baseline_summary
from el_experiment.run_dir import RunDir
from el_experiment.samples import Trajectories
from el_experiment.scenario import Scenario

__all__ = [
    "EXIT_CLAIMS_FAILED",
    "MODES",
    "HostsUnavailable",
    "LaunchError",
    "LaunchSummary",
    "RunOptions",
    "RunResult",
    "claims_exit_code",
    "default_run_dir",
    "launch",
    "run",
]

EXIT_CLAIMS_FAILED = 4
"""The exit code of run, reference, demo and analyze when a claim the scenario expects failed
(not 0, and not 2, bad input): a script or a CI job can tell a failed reproduction."""


def claims_exit_code(doc: dict | None) -> int:
    """EXIT_CLAIMS_FAILED when a metrics document has an expected claim that failed, else 0."""
    return EXIT_CLAIMS_FAILED if doc is not None and expected_claims_failed(doc) else 0


@dataclass
class RunResult:
    """A finished run: where it is, how it went, and its metrics document (None if not computed)."""

    out: Path
    launch: LaunchSummary
    metrics: dict | None = None
    lost: dict = field(default_factory=dict)
    rate_problems: list = field(default_factory=list)
    conflicts: list = field(default_factory=list)
    refused: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0 done, 1 messages lost or a stray sample used, 3 a node was killed (by the deployment,
        or died in a realtime run that went on without it) and not started again, EXIT_CLAIMS_FAILED
        a claim the scenario expects failed, 130 interrupted (as a shell reports SIGINT)."""
        if self.launch.interrupted:
            return 130
        if self.lost or self.conflicts:
            return 1
        if self.launch.killed or self.launch.died:
            return 3
        return claims_exit_code(self.metrics)


def default_run_dir(sc: Scenario, mode: str) -> Path:
    """runs/<scenario>-<mode>-<date>-<time>: new for every run, so no recording is overwritten."""
    return locate().runs / f"{sc.name}-{mode}-{time.strftime('%Y%m%d-%H%M%S')}"


def recorded_requests(run_dir: Path) -> tuple[str, ...]:
    """The operator requests an earlier run's topology manager took, to replay them."""
    path = RunDir(run_dir).report(TOPOLOGY)
    try:
        doc = json.loads(path.read_text())
        return tuple(parse_request(str(r["request"])).text() for r in doc.get("requests", []))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise LaunchError(f"{path}: cannot read the requests of that run ({exc})") from exc


def message_shortfall(out: Path) -> dict[str, tuple[int, int]]:
    """Per topic: (published by the nodes, recorded in the bag), where the bag has fewer."""
    published = published_by_nodes(out)
    recorded = json.loads(RunDir(out).report(RECORDER).read_text())["recorded"]
    return {t: (n, recorded.get(t, 0)) for t, n in sorted(published.items()) if n and recorded.get(t, 0) < n}


def collect_trajectories(sc: Scenario, out: Path) -> Trajectories:
    """The run's samples as the agents sent them (each agent's own record) plus the leader's formula."""
    steps = sc.n_steps + 1
    traj = Trajectories.allocate(steps, len(sc.agents), sc.agents[0].model.dof)
    traj.t[:] = np.arange(steps) * sc.period_s
    for col, a in enumerate(sc.agents):
        with np.load(RunDir(out).agent_samples(a.agent_id)) as data:
            k = data["k"]
            for name in ("q", "dq", "effort", "r_hat", "v_hat"):
                getattr(traj, name)[k, col] = data[name]
            # An agent without effort limits applies what it commands.
            traj.commanded[k, col] = data["commanded"] if "commanded" in data else data["effort"]
    for row in range(steps):
        t = row * sc.period_s
        traj.q0[row], traj.dq0[row] = sc.leader.position(t), sc.leader.velocity(t)
    return traj


def _agent_reports(sc: Scenario, out: Path) -> dict:
    rep = {}
    for a in sc.agents:
        with contextlib.suppress(OSError, ValueError):
            rep[f"agent_{a.agent_id}"] = json.loads(RunDir(out).report(f"agent_{a.agent_id}").read_text())
    return rep


RATE_HELD_FRACTION = 0.95   # realtime: a node held its rate when it ran this share of the asked ticks...
LATE_STEPS_FRACTION = 0.05  # ...and at most this share of its steps ran more than a period late


def realtime_rate_problems(reports: dict) -> list[str]:
    """One line per agent that did not hold its realtime rate, with the rate it achieved."""
    out = []
    for name, rep in sorted(reports.items()):
        rt = rep.get("realtime")
        if not rt:
            out.append(f"{name}: no realtime timing reported")
            continue
        late = rt.get("late_steps_fraction", 0.0)
        if rt["achieved_rate_hz"] < RATE_HELD_FRACTION * rt["asked_rate_hz"] or late > LATE_STEPS_FRACTION:
            out.append(f"{name}: {rt['achieved_rate_hz']:.0f} Hz of {rt['asked_rate_hz']:.0f} Hz asked, "
                       f"{100 * late:.0f} % of steps more than a period late (p99 lateness "
                       f"{rt['lateness_p99_ms']:.1f} ms)")
    return out


def stray_traffic(reports: dict) -> tuple[list[str], list[str]]:
    """From the agents' reports: (conflicts, refused). A conflict is a second, different sample
    for a step already taken, so another writer published on that topic and the run may differ
    from a clean one; refused messages (malformed, out of order, forged topology) changed nothing."""
    conflicts, refused = [], []
    for name, rep in sorted(reports.items()):
        if rep.get("conflicting_samples"):
            conflicts.append(f"{name} received {rep['conflicting_samples']} conflicting samples: a second writer "
                             f"published on one of its input topics, and the first sample received was used")
        if rep.get("dropped"):
            forged = rep.get("forged_topologies", 0)
            refused.append(f"{name} refused {rep['dropped']} messages" + (f", {forged} of them topology updates that "
                                                                          "are not the scenario's" if forged else ""))
    return conflicts, refused


def run(sc: Scenario, out: Path | None = None, options: RunOptions = RunOptions()) -> RunResult:
    """Run the scenario as a distributed system and measure it.

    Launches every node (:func:`launch`), compares what the nodes published with what the bag
    holds, and, when every node ran here, writes DIR/metrics.json from the agents' own records.
    Raises :class:`LaunchError` when the run fails.
    """
    out = Path(out) if out is not None else default_run_dir(sc, options.mode)
    summary = launch(sc, out, options)
    result = RunResult(out, summary)
    if RunDir(out).report(RECORDER).exists() and not options.nodes:
        result.lost = message_shortfall(out)
    if summary.interrupted or options.nodes:
        return result
    if any(n.startswith("agent_") for n in [*summary.killed, *summary.died]):
        # A killed agent left no record of its own; the bag holds what it published.
        if summary.died and not options.quiet:
            print(f"error: {', '.join(summary.died)} died during the run and was not started again (--respawn "
                  f"would): no metrics; the bag holds what it published", file=sys.stderr)
        return result
    traj = collect_trajectories(sc, out)
    note = None if options.quiet else (lambda text: print(f"  ({text})", file=sys.stderr))
    doc = metrics(traj, sc, options.mode, baseline_summary(sc, out, note))
    doc["wall_time_s"] = summary.wall_s
    doc["real_time_factor"] = sc.duration_s / summary.wall_s
    reports = _agent_reports(sc, out)
    result.conflicts, result.refused = stray_traffic(reports)
    doc["stray_traffic"] = {"conflicts": result.conflicts, "refused": result.refused}
    doc["controllers"] = {name: rep.get("controller") for name, rep in sorted(reports.items())}
    doc["realtime"] = reports if options.mode == "realtime" else None
    if doc["realtime"] is not None:
        result.rate_problems = realtime_rate_problems(doc["realtime"])
        doc["realtime_rate_held"] = not result.rate_problems
        doc["realtime_rate_problems"] = result.rate_problems
    write_metrics(doc, out)
    result.metrics = doc
    return result
