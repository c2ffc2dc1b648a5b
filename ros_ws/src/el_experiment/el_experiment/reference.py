"""The reference run: the whole network in one process, with the same functions and the same
sampling semantics as the distributed system (see :mod:`el_core.follower`)."""
from __future__ import annotations

import json
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from el_core.announcer import OperatedSchedule, Request
from el_core.control_laws import LawError, build_law
from el_core.controller import ControllerGains
from el_core.delay import LossyReceivers, received
from el_core.follower import FollowerCore, gather_held_inputs, leader_sample
from el_core.node_config import gains_from, law_values_of
from el_core.observer import ObserverGains
from el_experiment.metrics import from_strict, metrics, summary, write_metrics
from el_experiment.run_dir import RunDir
from el_experiment.samples import Trajectories
from el_experiment.scenario import Scenario, load_scenario, scenario_text


def make_follower(scenario: Scenario, agent_id: int) -> FollowerCore:
    """The :class:`FollowerCore` of one agent of the scenario, in its initial state."""
    spec = scenario.agent(agent_id)
    law = build_law(scenario.law, spec.model.dof, spec.model) if scenario.law is not None else None
    return FollowerCore(agent_id, spec.model, spec.disturbance, spec.q0, spec.dq0, spec.r_hat0, spec.v_hat0,
                        scenario.controller, scenario.observer, scenario.period_s, scenario.substeps,
                        spec.effort_limit, spec.engine, spec.control_steps, law)


class RunDiverged(ValueError):
    """The reference run's state left the reals (an unstable loop: gains below their boundary,
    too long a physics step, too much delay): a result of the run, not a fault of the program."""


def _step_all(cores: Sequence[FollowerCore], sensing, estimate, used: dict[int, dict], t: float) -> None:
    """Every core's step, each on the samples it received (``used[agent_id]``)."""
    for core in cores:
        try:
            core.step(gather_held_inputs(core.agent_id, sensing, estimate, used[core.agent_id], core.gains[0].mu,
                                         len(core.q)))
        except LawError:
            raise
        except (ValueError, OverflowError, FloatingPointError) as exc:
            # The closed forms meet an infinite or NaN state as a math domain error or an overflow.
            raise RunDiverged(f"agent {core.agent_id} at t = {t:g} s: its state left the reals ({exc})") from None


@dataclass(frozen=True)
class GainChange:
    """Agent ``agent_id`` uses these gains from step ``k`` on (its sample k + 1 is the first they
    shape): a live parameter change as an agent node records it."""

    agent_id: int
    k: int
    controller: ControllerGains
    observer: ObserverGains
    law: tuple[tuple[str, float], ...] = ()
    """Values of the plugin law's live parameters (name without ``law.``), set at the same step."""

    @classmethod
    def recorded(cls, agent_id: int, change: Mapping) -> GainChange:
        """The change as an agent records it (its report's ``gain_changes``, the bag's
        /el/agent_<i>/gains): k, the six gains and any ``law.NAME`` values."""
        controller, observer = gains_from(change)
        return cls(agent_id, int(change["k"]), controller, observer, tuple(sorted(law_values_of(change).items())))


def run_reference(scenario: Scenario, progress: Callable[[int, int], None] | None = None,
                  gain_changes: Sequence[GainChange] = (), topology_requests: Sequence[Request] = ()) -> Trajectories:
    """Run the scenario in one process; returns samples k = 0..K (t_K = duration).

    ``gain_changes`` replays live gain changes at the steps the agents recorded them;
    ``topology_requests`` the operator's requests to the topology manager at the times they
    took effect (:func:`el_core.announcer.parse_request` of its report's ``requests``). With the
    scenario's ``observer.bypass`` every estimate is set to the leader's exact state before each
    sample (a diagnostic: no distributed agent knows it); with its ``loss`` each agent holds the
    last sample it got of each sender (el_core.delay.LossyReceivers). Raises :class:`RunDiverged`."""
    ids = scenario.agent_ids
    cores = [make_follower(scenario, aid) for aid in ids]
    due: dict[int, list[GainChange]] = {}
    for g in gain_changes:
        if g.agent_id not in ids:
            raise ValueError(f"gain change for agent {g.agent_id}, which is not in the scenario")
        due.setdefault(g.k, []).append(g)
    steps = scenario.n_steps
    traj = Trajectories.allocate(steps + 1, len(ids), scenario.agents[0].model.dof)
    topo = OperatedSchedule(scenario.topology, topology_requests) if topology_requests else scenario.topology
    leader, h = scenario.leader, scenario.period_s
    delay = scenario.delay
    # The samples of the last delay.steps + 1 steps: an agent's step k uses those of step k - d.
    sent: deque[dict] = deque(maxlen=delay.steps + 1)
    lossy = LossyReceivers(scenario.loss, steps) if scenario.loss.percent > 0 else None
    for k in range(steps + 1):
        t = k * h
        if scenario.observer_bypass:
            for core in cores:
                core.set_estimate(leader.position(t), leader.velocity(t))
        samples = {core.agent_id: core.sample() for core in cores}
        samples[0] = leader_sample(k, leader.position(t), leader.velocity(t))
        traj.store(k, t, samples, ids)
        sent.append(samples)
        if k == steps:
            break
        t_ns = k * scenario.period_ns
        sensing, estimate = topo.sensing_edges(t_ns), topo.estimate_edges(t_ns)
        for g in due.get(k, ()):
            core = cores[ids.index(g.agent_id)]
            core.set_gains(g.controller, g.observer)
            core.set_law_values(dict(g.law))
        if lossy is None:
            shared = received(sent[0], k - delay.data_step(k), h, delay)
            used = {core.agent_id: shared for core in cores}
        else:
            used = {core.agent_id: lossy.used(core.agent_id, sent[0], k, h, delay) for core in cores}
        _step_all(cores, sensing, estimate, used, t)
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
    return traj


def baseline_summary(scenario: Scenario, run_dir: Path, note: Callable[[str], None] | None = None) -> dict | None:
    """The summary of the scenario's ``baseline`` run (the mu = 1.5 run) for claims 4 and 5.

    Taken from a sibling run directory ``run_dir.parent / <baseline name>`` when its metrics.json
    covers the same duration; otherwise computed with the reference run (``note`` is told so).
    None when the scenario names no baseline.
    """
    if scenario.baseline is None:
        return None
    base = load_scenario(Path(scenario.source).parent / scenario.baseline)
    if abs(base.duration_s - scenario.duration_s) > 1e-9:
        base = base.with_duration(scenario.duration_s)
    sibling = RunDir(Path(run_dir).parent / base.name).metrics
    if sibling.exists():
        doc = json.loads(sibling.read_text())
        if abs(doc.get("duration_s", -1) - scenario.duration_s) < 1e-9 and "summary" in doc:
            return from_strict(doc["summary"])
    if note is not None:
        note(f"computing the baseline {base.name} with the reference run for claims 4/5")
    return dict(summary(run_reference(base), base), mu=base.controller.mu)


def reference_run(scenario: Scenario, out: Path, note: Callable[[str], None] | None = None,
                  progress: Callable[[int, int], None] | None = None) -> dict:
    """Run the scenario in one process and write ``out``/metrics.json, samples.npz and scenario.yaml;
    ``progress(k, steps)`` as in :func:`run_reference`.

    Returns the metrics document (docs/analysis.md, "metrics.json") with its wall time and real-time factor.
    """
    out = Path(out)
    t0 = time.perf_counter()
    traj = run_reference(scenario, progress)
    wall = time.perf_counter() - t0
    doc = metrics(traj, scenario, "reference", baseline_summary(scenario, out, note))
    doc["wall_time_s"] = wall
    doc["real_time_factor"] = scenario.duration_s / wall
    write_metrics(doc, out)
    traj.save(RunDir(out).reference_samples)
    RunDir(out).scenario_copy.write_text(scenario_text(scenario))
    return doc
