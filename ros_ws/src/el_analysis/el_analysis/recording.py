"""A run's recording read back from its bag alone (no rclpy, no node logs).

Messages are decoded by mcap-ros2-support's decoder, independent of the project's own codec;
every series is indexed by its header stamp (k = stamp / h), so a missing or repeated sample
shows up as a gap or a duplicate in :attr:`Recording.problems` instead of shifting the series.
"""
from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.records import Metadata
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from el_bag.bag import BAG_METADATA, SCENARIO_RECORD, read_readable
from el_core.node_config import LAW_PREFIX
from el_core.stamps import run_time_of
from el_experiment.run_dir import RunDir
from el_experiment.samples import Trajectories
from el_experiment.scenario import Scenario, ScenarioError, parse_scenario

STATE = re.compile(r"^/el/agent_(\d+)/(state|estimate|commanded)$")
EVENTS_TOPIC = "/el/events"  # el_msgs_shim.conventions.EVENTS_TOPIC (that module needs rclpy)
GAINS = re.compile(r"^/el/agent_(\d+)/gains$")
START_TOPIC = "/el/start"
MAX_WAITING = 100_000
"""Realtime samples kept while the bag has not yet given the epoch of t = 0."""


class AnalysisError(ValueError):
    """The run directory or its bag cannot be analysed; says which file and why."""


@dataclass
class TopologyRecord:
    """One /el/topology update: edges (source, target, weight) in force on [from_s, until_s)."""

    from_s: float
    until_s: float
    sigma: int
    sensing: tuple
    estimate: tuple
    sensing_outage: bool
    estimate_outage: bool
    origin: str = "schedule"


def topology_segments(updates: list) -> list:
    """The edges in force, one record per interval: the manager announces a segment a horizon at
    a time (several updates with one from_s, the last reaching furthest) and an update may be cut
    short by the next one (an operator's request)."""
    by_from: dict = {}
    for u in updates:
        held = by_from.get(u.from_s)
        if held is None or u.until_s > held.until_s:
            by_from[u.from_s] = u
    ordered = [by_from[f] for f in sorted(by_from)]
    return [replace(u, until_s=min(u.until_s, nxt.from_s)) for u, nxt in itertools.pairwise(ordered)] + ordered[-1:]


def outage_spans(rec, family: str = "estimate") -> list:
    """(from_s, until_s, origin) of every outage of G_B (or G_A) the bag's /el/topology shows,
    touching spans of one origin joined."""
    spans: list = []
    for u in topology_segments(rec.topology):
        if not (u.estimate_outage if family == "estimate" else u.sensing_outage):
            continue
        end = min(u.until_s, rec.scenario.duration_s)
        if spans and abs(spans[-1][1] - u.from_s) < 1e-12 and spans[-1][2] == u.origin:
            spans[-1] = (spans[-1][0], end, u.origin)
        else:
            spans.append((u.from_s, end, u.origin))
    return spans


@dataclass
class Recording:
    run_dir: Path
    scenario: Scenario
    mode: str
    traj: Trajectories
    topology: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)
    truncated: str | None = None
    first_sample_log_ns: int | None = None
    last_sample_log_ns: int | None = None
    # What the launcher did to the run (DIR/events.jsonl) and, for a deployed run, each host's
    # link counters (DIR/network.json); empty / None where the run has none.
    events: list = field(default_factory=list)
    network: dict | None = None
    # Live gain changes the agents published on /el/agent_<i>/gains: agent, k, t_s, the gains, what changed.
    gain_changes: list = field(default_factory=list)
    # The launcher's DIR/timeline.json: simulated against wall time (None for a run without it).
    timeline: dict | None = None

    @property
    def wall_s(self) -> float | None:
        if self.first_sample_log_ns is None or self.last_sample_log_ns is None:
            return None
        return (self.last_sample_log_ns - self.first_sample_log_ns) / 1e9

    @property
    def real_time_factor(self) -> float | None:
        w = self.wall_s
        return self.scenario.duration_s / w if w else None


MAX_EVENTS_BYTES = 10 * 1024 * 1024


def run_events(run_dir: Path) -> list[dict]:
    """The events of DIR/events.jsonl (partitions, reconnections, kills), in order; lines that are
    not events are skipped (the file is the launcher's, a reader must not fail on a torn line)."""
    path = RunDir(run_dir).events
    try:
        with open(path, "rb") as fh:
            text = fh.read(MAX_EVENTS_BYTES).decode("utf-8", errors="replace")
    except OSError:
        return []
    events = []
    for line in text.splitlines():
        try:
            e = json.loads(line)
        except ValueError:
            continue
        if isinstance(e, dict) and isinstance(e.get("kind"), str) and isinstance(e.get("t_s"), (int, float)):
            events.append(e)
    return events


def event_spans(events: list[dict], end_s: float) -> list[tuple[str, str, float, float]]:
    """(kind, target, from t, to t) in simulated seconds: a partition to its reconnection (the same
    instant in lockstep, where simulated time waits), a kill (by the deployment), a repair (the
    launcher's restart of a node paused past its lease) or a death (any other) to the node's
    restart, or to the end of the run. Events before simulated time began (no t_s) have no place
    on a time axis."""
    events = [e for e in events if isinstance(e.get("t_s"), (int, float))]
    spans = []
    for k, e in enumerate(events):
        later = [f for f in events[k + 1:] if f.get("target") == e.get("target")]
        if e["kind"] == "partition":
            end = next((f["t_s"] for f in later if f["kind"] == "reconnect"), end_s)
            spans.append(("partition", e["target"], float(e["t_s"]), float(end)))
        elif e["kind"] in ("kill", "died", "repair"):
            before = [f for f in events[:k] if f.get("target") == e.get("target")]
            if e["kind"] == "died" and before and before[-1]["kind"] in ("kill", "repair"):
                continue   # the launcher's note of the kill just before it
            end = next((f["t_s"] for f in later if f["kind"] == "restart"), None)
            spans.append((e["kind"], e["target"], float(e["t_s"]), float(end) if end is not None else end_s))
    return spans


def _event(msg) -> list[dict]:
    """The launcher's event of a recorded /el/events message (see el_msgs_shim.diagnostics.encode_event)."""
    out = []
    for st in msg.status:
        e = {kv.key: kv.value for kv in st.values}
        try:
            e["t_s"] = float(e["t_s"]) if e.get("t_s") not in (None, "None") else None
            for key in ("wall_s", "for_s", "at_s"):
                if key in e:
                    e[key] = float(e[key])
        except ValueError:
            continue
        if isinstance(e.get("kind"), str) and e.get("t_s") is not None:
            out.append(e)
    return out


def _gain_change(agent_id: int, msg) -> list[dict]:
    """An agent's live gain change (el_msgs_shim.diagnostics.encode_gains) as a dict."""
    out = []
    for st in msg.status:
        kv = {v.key: v.value for v in st.values}
        try:
            change = {"agent": agent_id, "k": int(kv["k"]), "t_s": float(kv["t_s"]),
                      "changed": kv.get("changed", "").split()}
            for name in ("mu", "eta", "beta", "epsilon", "omega1", "omega2"):
                change[name] = float(kv[name])
            for name in sorted(n for n in kv if n.startswith(LAW_PREFIX)):   # a plugin law's live values
                change[name] = float(kv[name])
        except (KeyError, ValueError):
            continue
        out.append(change)
    return out


def _json_file(path: Path) -> dict | None:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _bag_files(run_dir: Path) -> list[Path]:
    """The bag's files in order: as metadata.yaml lists them (a recorder that restarted split
    the bag), else by their number."""
    bag = RunDir(run_dir).bag
    files = list(bag.glob("*.mcap")) if bag.is_dir() else []
    if not files:
        raise AnalysisError(f"{run_dir}: no bag (expected {bag}/*.mcap, written by the recorder)")
    listed = _bag_metadata(run_dir).get("relative_file_paths") or []
    if isinstance(listed, list) and listed and all((bag / str(n)).is_file() for n in listed):
        return [bag / str(n) for n in listed]
    number = lambda p: int(m.group(1)) if (m := re.search(r"_(\d+)\.mcap$", p.name)) else 0  # noqa: E731
    return sorted(files, key=lambda p: (number(p), p.name))


def _bag_metadata(run_dir: Path) -> dict:
    try:
        doc = yaml.safe_load((RunDir(run_dir).bag / BAG_METADATA).read_text())
        info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    except (OSError, yaml.YAMLError):
        return {}
    return info if isinstance(info, dict) else {}


def recording_gaps(run_dir: Path) -> list[str]:
    """The intervals a split bag says nothing was recorded in (its recorder restarted)."""
    raw = (_bag_metadata(run_dir).get("custom_data") or {}).get("el.gaps")
    try:
        gaps = json.loads(raw) if raw else []
    except ValueError:
        return [f"{RunDir(run_dir).bag / BAG_METADATA}: custom_data el.gaps is not JSON"]
    out = []
    for g in gaps if isinstance(gaps, list) else []:
        if isinstance(g, dict):
            secs = g.get("seconds")
            span = f"{secs:.3f} s (wall)" if isinstance(secs, (int, float)) else "an unknown time"
            out.append(f"the recorder restarted: nothing was recorded for {span} between {g.get('after')} and "
                       f"{g.get('before')}")
    return out


def recorded_scenario_name(run_dir: Path) -> str | None:
    """The name of the scenario a bag was recorded from, reading each file only up to its
    'el_scenario' record (written at the start of the file; a recorder killed at its start may
    have left the first file without it), or None if there is no such bag."""
    try:
        paths = _bag_files(Path(run_dir))
    except AnalysisError:
        return None
    for path in paths:
        with open(path, "rb") as fh:
            try:
                for rec in StreamReader(fh).records:
                    if isinstance(rec, Metadata) and rec.name == SCENARIO_RECORD:
                        data = yaml.safe_load(rec.metadata["yaml"])
                        return str(data.get("name") or Path(rec.metadata.get("path", path)).stem)
            except Exception:  # a damaged file has no name to offer
                continue
    return None


def _read_parts(run_dir: Path) -> tuple[Path, list[tuple], dict, str | None]:
    """The bag's files read: (first file, [(channels, schemas, messages)] per file, the metadata
    records (each from the first file that holds it), what was wrong with any file or None)."""
    files = _bag_files(run_dir)
    parts: list[tuple] = []
    problems: list[str] = []
    metadata: dict = {}
    for path in files:
        schemas, channels, messages, meta, problem = read_readable(path)
        parts.append((channels, schemas, messages))
        for name, record in meta.items():
            metadata.setdefault(name, record)
        if problem:
            problems.append(problem)
    return files[0], parts, metadata, "; ".join(problems) or None


def _recorded_scenario(path: Path, info: dict | None, expect_scenario: str | None) -> Scenario:
    """The scenario the bag carries, cut to the run's length."""
    if info is None:
        raise AnalysisError(f"{path}: the bag has no 'el_scenario' metadata record (not recorded by this project, "
                            "or cut before its start)")
    try:
        source = info.get("path", str(path))
        sc = parse_scenario(yaml.safe_load(info["yaml"]), source, default_name=Path(source).stem)
        duration = float(info.get("duration_s", sc.duration_s))
        if duration and abs(duration - sc.duration_s) > 1e-12:
            sc = sc.with_duration(duration)
    except (ScenarioError, yaml.YAMLError, ValueError) as exc:
        raise AnalysisError(f"{path}: the scenario stored in the bag does not load: {exc}") from exc
    if expect_scenario is not None and expect_scenario != sc.name:
        raise AnalysisError(f"{path}: the bag was recorded from scenario {sc.name!r}, not {expect_scenario!r}")
    return sc


class _SampleFiler:
    """Files each decoded message of a bag into the recording: samples into the series (once per
    topic and step), topology updates, events and gain changes into their lists."""

    def __init__(self, rec: Recording) -> None:
        self.rec, sc = rec, rec.scenario
        self.period_ns, self.steps, self.period_s = round(sc.period_s * 1e9), sc.n_steps + 1, sc.period_s
        self.col = {a.agent_id: c for c, a in enumerate(sc.agents)}
        self.seen: set[tuple[str, int]] = set()
        self.events: list[dict] = []
        # Realtime: samples are stamped on the wall clock from the epoch on /el/start
        # (el_core.stamps); one filed before the epoch waits for it.
        self.epoch_ns = 0
        self.waiting: list[tuple[str, Any, int]] = []

    @staticmethod
    def wanted(topic: str) -> bool:
        return bool(STATE.match(topic) or GAINS.match(topic)
                    or topic in ("/el/leader/state", "/el/topology", EVENTS_TOPIC, START_TOPIC))

    def file(self, topic: str, msg: Any, log_time: int) -> None:
        rec = self.rec
        if topic == START_TOPIC:
            if self.epoch_ns <= 0:
                self.epoch_ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
                waiting, self.waiting = self.waiting, []
                for args in waiting:
                    self.file(*args)
            return
        if topic == "/el/topology":
            # Every update as recorded; topology_segments makes one record per interval of them
            # (a restarted manager's repeats and the horizon's extensions included).
            rec.topology.append(_topology(msg))
            return
        if topic == EVENTS_TOPIC:
            self.events.extend(_event(msg))
            return
        gains = GAINS.match(topic)
        if gains:
            rec.gain_changes.extend(_gain_change(int(gains.group(1)), msg))
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.epoch_ns <= 0 and stamp >= self.steps * self.period_ns and self.rec.mode == "realtime":
            if len(self.waiting) < MAX_WAITING:
                self.waiting.append((topic, msg, log_time))
            return
        k = self._step(topic, run_time_of(stamp, self.epoch_ns, legacy=True))
        if k is not None:
            self._sample(topic, k, msg, log_time)

    def _step(self, topic: str, stamp: int) -> int | None:
        """The step of a sample at run time ``stamp`` [ns], or None for one off the grid, past the
        run or a repeat."""
        if stamp % self.period_ns:
            self.rec.problems.append(f"{topic}: stamp {stamp} ns is off the sample grid")
            return None
        k = stamp // self.period_ns
        if k >= self.steps:
            return None
        if (topic, k) in self.seen:
            self.rec.problems.append(f"{topic}: duplicate sample at t = {k * self.period_s:g} s")
            return None
        self.seen.add((topic, k))
        return k

    def _sample(self, topic: str, k: int, msg: Any, log_time: int) -> None:
        rec, traj = self.rec, self.rec.traj
        if topic == "/el/leader/state":
            traj.q0[k], traj.dq0[k] = msg.position, msg.velocity
            return
        target = STATE.match(topic)
        assert target is not None  # every other topic was filed before
        i = int(target.group(1))
        if i not in self.col:
            rec.problems.append(f"{topic}: agent {i} is not in the scenario")
            return
        c = self.col[i]
        if target.group(2) == "state":
            traj.q[k, c], traj.dq[k, c], traj.effort[k, c] = msg.position, msg.velocity, msg.effort
            rec.first_sample_log_ns = min(rec.first_sample_log_ns or log_time, log_time)
            rec.last_sample_log_ns = max(rec.last_sample_log_ns or log_time, log_time)
        elif target.group(2) == "commanded":
            traj.commanded[k, c] = msg.effort
        else:
            traj.r_hat[k, c], traj.v_hat[k, c] = msg.position, msg.velocity


def read_recording(run_dir: Path, expect_scenario: str | None = None) -> Recording:
    """Rebuild every agent's and the leader's series, the topology and the counts from the bag."""
    run_dir = Path(run_dir)
    path, parts, metadata, problem = _read_parts(run_dir)
    info = metadata.get(SCENARIO_RECORD)
    sc = _recorded_scenario(path, info, expect_scenario)
    assert info is not None
    steps = sc.n_steps + 1
    traj = Trajectories.allocate(steps, len(sc.agents), sc.agents[0].model.dof)
    traj.t[:] = np.arange(steps) * sc.period_s
    rec = Recording(run_dir, sc, info.get("mode", "?"), traj, truncated=problem, events=run_events(run_dir),
                    network=_json_file(RunDir(run_dir).network), timeline=_json_file(RunDir(run_dir).timeline))
    filer = _SampleFiler(rec)
    for channels, schemas, messages in parts:
        # One factory per file: it caches decoders by schema id, and each file numbers its own.
        factory = DecoderFactory()
        decoders: dict[int, Callable[[bytes], Any] | None] = {}
        for m in messages:
            ch = channels.get(m.channel_id)
            if ch is None:
                continue
            rec.counts[ch.topic] = rec.counts.get(ch.topic, 0) + 1
            if not filer.wanted(ch.topic):
                continue
            dec = decoders.get(ch.schema_id)
            if dec is None:
                dec = decoders[ch.schema_id] = factory.decoder_for(ch.message_encoding, schemas.get(ch.schema_id))
            if dec is None:
                raise AnalysisError(f"{ch.topic}: no decoder for its encoding {ch.message_encoding!r}")
            filer.file(ch.topic, dec(m.data), m.log_time)
    for c, a in enumerate(sc.agents):
        if a.effort_limit is None:
            traj.commanded[:, c] = traj.effort[:, c]   # without limits the applied is the commanded
    rec.problems.extend(recording_gaps(run_dir))
    rec.problems.extend(_gaps(traj, sc))
    if problem:
        rec.problems.append(problem)
    rec.gain_changes.sort(key=lambda c: (c["t_s"], c["agent"]))
    if filer.events:
        # The bag's own record of the events wins; events.jsonl serves runs recorded without it.
        rec.events = filer.events
    return rec


def _gaps(traj, sc) -> list[str]:
    out = []
    series = [("/el/leader/state", traj.q0[:, 0])]
    for c, a in enumerate(sc.agents):
        series += [(f"/el/agent_{a.agent_id}/state", traj.q[:, c, 0]),
                   (f"/el/agent_{a.agent_id}/estimate", traj.r_hat[:, c, 0])]
        if a.effort_limit is not None:
            series.append((f"/el/agent_{a.agent_id}/commanded", traj.commanded[:, c, 0]))
    for topic, values in series:
        missing = np.nonzero(np.isnan(values))[0]
        if missing.size:
            # Runs of consecutive missing steps, reported as time intervals.
            breaks = np.nonzero(np.diff(missing) > 1)[0]
            starts = np.r_[missing[0], missing[breaks + 1]]
            ends = np.r_[missing[breaks], missing[-1]]
            spans = ", ".join(f"[{s * sc.period_s:g}, {e * sc.period_s:g}] s" for s, e in list(zip(starts, ends))[:5])
            more = f" and {len(starts) - 5} more" if len(starts) > 5 else ""
            out.append(f"{topic}: {missing.size} samples missing: {spans}{more}")
    return out


def _topology(msg) -> TopologyRecord:
    by = {s.name: s for s in msg.status}

    def edges(name):
        out = []
        for kv in by[name].values:
            j, i = kv.key.split("->")
            out.append((int(j), int(i), float(kv.value)))
        return tuple(out)
    sched = {kv.key: kv.value for kv in by["schedule"].values}
    until = int(sched["valid_until_ns"])
    return TopologyRecord(msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9,
                          until / 1e9 if until >= 0 else float("inf"), int(sched["sigma"]), edges("G_A"),
                          edges("G_B"), by["G_A"].message == "outage", by["G_B"].message == "outage",
                          sched.get("origin", "schedule"))
