"""A soak: the network run for a long wall time, watched at intervals, checked to stay flat.

``scripts/el soak [SCENARIO] --minutes M --mode lockstep|realtime`` runs the scenario's network
for about M minutes of wall time. Its simulated time repeats the scenario's schedule: the graphs
go on switching by the scenario's own (periodic) switching law, and every outage comes again once
per scenario length (a copy of the scenario, DIR/soak_scenario.yaml, says so). A realtime soak's
simulated length is its wall time; a lockstep soak's is M minutes times the real-time factor of a
short calibration run made first.

Every ``interval_s`` of wall time the soak records, per node, its resident memory and CPU time
(from /proc), what it has published (and the recorder, recorded), the agents' step lateness in
realtime (from each node's status, DIR/status/NAME.json), and the bag's size on disk. The bag is
split, as rosbag2 does, at the size the user sets. At the end, DIR/soak.json holds every sample
and the verdicts, DIR/soak.png draws them, and the run is flat when

- no node's resident memory grows by more than MEMORY_GROWTH_MAX after the settling time;
- nothing published is missing from the bag;
- realtime: no agent's p99 lateness in the last quarter of the run exceeds its first quarter's
  (after settling) by more than LATENESS_DRIFT_MAX_MS plus LATENESS_DRIFT_RATIO of it.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

from el_analysis.figures import draw_soak
from el_bringup.launcher import message_shortfall
from el_bringup.nodes import RECORDER
from el_bringup.supervision.options import RunOptions
from el_bringup.supervision.pauses import stat_fields
from el_bringup.supervision.run_state import simulated_time_s
from el_bringup.supervision.supervisor import launch
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario, load_scenario

MEMORY_GROWTH_MAX = 0.05       # a node's RSS may grow this share over its value at the settling time
LATENESS_DRIFT_MAX_MS = 1.0    # realtime: the last quarter's p99 may exceed the first's by this...
LATENESS_DRIFT_RATIO = 0.5     # ...plus this share of it
CALIBRATION_S = 4.0            # simulated length of the lockstep calibration run [s]
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


class SoakError(ValueError):
    """A soak that cannot be made as asked (one line, naming what)."""


@dataclass(frozen=True)
class SoakOptions:
    """How long and how a soak runs.

    Parameters
    ----------
    minutes
        Wall time to run [min].
    mode
        ``lockstep`` or ``realtime``.
    interval_s
        Wall time between two samples of the nodes [s].
    settle_s
        Wall time after which memory must stay flat [s] (start-up and the first histories fill).
    max_bag_mb
        Split the bag into files of this many MiB (0: one file).
    domain_id
        ROS_DOMAIN_ID; None picks a free one.
    fault_storm_s, fault_group, fault_seed
        A fault storm through the whole soak: every ``fault_storm_s`` of simulated time,
        ``fault_group`` nodes killed at once and started again (RunOptions); None: no faults.
    """

    minutes: float = 30.0
    mode: str = "lockstep"
    interval_s: float = 15.0
    settle_s: float = 60.0
    max_bag_mb: float = 50.0
    domain_id: int | None = None
    fault_storm_s: float | None = None
    fault_group: int = 1
    fault_seed: int = 0


def soak_scenario(sc: Scenario, duration_s: float, out: Path) -> Scenario:
    """The scenario cut or extended to ``duration_s`` (whole periods), every outage repeated once
    per scenario length; written to DIR/soak_scenario.yaml and loaded from there."""
    data = yaml.safe_load(Path(sc.source).read_text())
    length = sc.duration_s
    steps = max(1, math.floor(duration_s / sc.period_s + 1e-9))
    duration = steps * sc.period_s
    outages = []
    for k in range(math.ceil(duration / length)):
        for o in data.get("outages") or []:
            start, end = o["start_s"] + k * length, min(o["end_s"] + k * length, duration)
            if start < duration:
                outages.append({**o, "start_s": round(start, 9), "end_s": round(end, 9)})
    data.update(name=f"{sc.name}_soak", duration_s=round(duration, 9), outages=outages,
                description=f"{sc.name}, soaked: its schedule repeated every {length:g} s for {duration:g} s")
    _absolute_model_files(data, Path(sc.source).parent)
    path = out / "soak_scenario.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_scenario(path)


def _absolute_model_files(data: dict, base: Path) -> None:
    """URDF paths relative to the scenario, made absolute: the copy lives in the run directory."""
    for agent in data.get("agents") or []:
        model = agent.get("model") if isinstance(agent, dict) else None
        if isinstance(model, dict) and isinstance(model.get("urdf"), str) and not Path(model["urdf"]).is_absolute():
            model["urdf"] = str((base / model["urdf"]).resolve())


def calibrated_duration(sc: Scenario, options: SoakOptions, out: Path, say: Callable[[str], None]) -> float:
    """Simulated seconds that take about ``options.minutes`` of wall time: the wall time itself
    in realtime, else measured by a short lockstep run of the same network."""
    wall_s = options.minutes * 60.0
    if options.mode == "realtime":
        return wall_s
    cut = sc.with_duration(min(CALIBRATION_S, sc.duration_s))
    summary = launch(cut, out / "calibration", RunOptions(mode="lockstep", quiet=True, domain_id=options.domain_id))
    rtf = summary.steady_real_time_factor or (cut.duration_s / summary.wall_s)
    say(f"  calibration: {cut.duration_s:g} s of lockstep at a real-time factor of {rtf:.3f}")
    # Whole seconds (the schedules' grid), at least one period.
    return max(sc.period_s, float(math.floor(wall_s * rtf)))


def _proc_usage(pid: int) -> tuple[float, float] | None:
    """(resident memory [MB], CPU time [s]) of a live process, None when it is gone."""
    try:
        rss_kb = next(float(line.split()[1]) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                      if line.startswith("VmRSS:"))
        fields = stat_fields(pid)
        if fields is None:
            return None
        return rss_kb / 1024, (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    except (OSError, StopIteration, ValueError, IndexError):
        return None


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
        return doc if isinstance(doc, dict) else {}
    except (OSError, ValueError):
        return {}


class Sampler(threading.Thread):
    """Samples the run's nodes every ``interval_s`` until :meth:`stop` (module docstring)."""

    def __init__(self, sc: Scenario, out: Path, interval_s: float, mode: str) -> None:
        super().__init__(daemon=True)
        self.sc, self.out, self.interval_s, self.mode = sc, out, interval_s, mode
        self.rows: list[dict] = []
        self._halt = threading.Event()
        self.t0 = time.monotonic()

    def stop(self) -> None:
        self._halt.set()
        self.join()

    def run(self) -> None:
        while not self._halt.wait(self.interval_s):
            row = self.sample()
            if row["nodes"]:
                self.rows.append(row)

    def sample(self) -> dict:
        pids = _read_json(RunDir(self.out).run_info).get("pids") or {}
        nodes = {}
        for name, pid in sorted(pids.items()):
            usage = _proc_usage(int(pid)) if isinstance(pid, int) else None
            if usage is None:
                continue
            status = _read_json(RunDir(self.out).status_of(name))
            nodes[name] = {"pid": pid, "rss_mb": round(usage[0], 2), "cpu_s": round(usage[1], 2),
                           "published": sum((status.get("published") or {}).values()),
                           **({"recorded": sum((status.get("recorded") or {}).values())} if "recorded" in status
                              else {}),
                           **({"steps": status["steps"]} if "steps" in status else {}),
                           **({"lateness": status["interval"]} if status.get("interval") else {})}
        # The run's time now, as the nodes' CPU is read now: their statuses' steps lag by the
        # status period.
        sim_s = simulated_time_s(self.out, self.sc, self.mode)
        bag = sorted(RunDir(self.out).bag.glob("*.mcap"))
        return {"wall_s": round(time.monotonic() - self.t0, 2),
                "sim_s": round(sim_s, 3) if sim_s is not None else None,
                "bag_bytes": sum(p.stat().st_size for p in bag if p.exists()), "bag_files": len(bag),
                "nodes": nodes}


def memory_verdicts(rows: list[dict], settle_s: float) -> dict[str, dict]:
    """Per node: its RSS at the first sample after settling, its largest later, the growth. A node
    started again after settling (a fault storm) is judged across its processes: the largest RSS
    of its last quarter of samples against the largest of its first half (each process starts
    small, and one killed young never reaches its working size, so neither its own first sample
    nor a short stretch says anything; a leak that outlives a restart still shows)."""
    series: dict[str, list[tuple[int, float]]] = {}
    for row in rows:
        if row["wall_s"] >= settle_s:
            for name, n in row["nodes"].items():
                series.setdefault(name, []).append((n["pid"], n["rss_mb"]))
    out: dict[str, dict] = {}
    for name, points in series.items():
        rss = [r for _, r in points]
        restarted = len({pid for pid, _ in points}) > 1
        if restarted and len(points) >= 4:
            settled, top = max(rss[:len(points) // 2]), max(rss[-(len(points) // 4):])
        else:
            mine = [r for pid, r in points if pid == points[-1][0]]
            settled, top = mine[0], max(mine)
        out[name] = {"pid": points[-1][0], "settled_mb": settled, "max_mb": top, "restarted": restarted,
                     "growth": top / settled - 1 if settled else 0.0}
        out[name]["flat"] = out[name]["growth"] <= MEMORY_GROWTH_MAX
    return out


def lateness_verdicts(rows: list[dict], settle_s: float) -> dict[str, dict]:
    """Realtime: per agent, the median interval p99 lateness of the first and the last quarter
    of the samples after settling, and whether it drifted."""
    series: dict[str, list[float]] = {}
    for row in rows:
        if row["wall_s"] < settle_s:
            continue
        for name, n in row["nodes"].items():
            p99 = (n.get("lateness") or {}).get("lateness_p99_ms")
            if p99 is not None:
                series.setdefault(name, []).append(p99)
    out = {}
    for name, values in series.items():
        q = max(1, len(values) // 4)
        first, last = _median(values[:q]), _median(values[-q:])
        out[name] = {"first_quarter_p99_ms": first, "last_quarter_p99_ms": last,
                     "flat": last <= first * (1 + LATENESS_DRIFT_RATIO) + LATENESS_DRIFT_MAX_MS}
    return out


def _median(values: list[float]) -> float:
    s = sorted(values)
    return s[len(s) // 2]


def cpu_per_simulated_second(rows: list[dict]) -> dict[str, list[float | None]]:
    """Per node, per interval: CPU seconds per simulated second (None across a respawn)."""
    out: dict[str, list[float | None]] = {}
    for a, b in itertools.pairwise(rows):
        ds = (b["sim_s"] or 0) - (a["sim_s"] or 0)
        for name, nb in b["nodes"].items():
            na = a["nodes"].get(name)
            ok = na is not None and na["pid"] == nb["pid"] and ds > 0
            out.setdefault(name, []).append(round((nb["cpu_s"] - na["cpu_s"]) / ds, 4) if ok and na else None)
    return out


def soak(sc: Scenario, out: Path, options: SoakOptions, say: Callable[[str], None] = print) -> dict:
    """Run the soak (module docstring); returns the document written to DIR/soak.json."""
    if options.minutes <= 0 or options.interval_s <= 0:
        raise SoakError("--minutes and --interval must be positive")
    out.mkdir(parents=True, exist_ok=True)
    duration = calibrated_duration(sc, options, out, say)
    soaked = soak_scenario(sc, duration, out)
    say(f"{sc.name}: {options.mode} soak of about {options.minutes:g} min: {soaked.duration_s:g} s simulated, "
        f"the schedule repeated every {sc.duration_s:g} s, sampled every {options.interval_s:g} s -> {out}")
    sampler = Sampler(soaked, out, options.interval_s, options.mode)
    sampler.start()
    started = time.monotonic()
    try:
        summary = launch(soaked, out, RunOptions(
            mode=options.mode, domain_id=options.domain_id, quiet=False, status_period_s=min(options.interval_s, 5.0),
            max_bagfile_size=int(options.max_bag_mb * 2 ** 20), stall_timeout_s=60.0,
            fault_storm_s=options.fault_storm_s, fault_group=options.fault_group, fault_seed=options.fault_seed))
    finally:
        sampler.stop()
    rows = sampler.rows
    doc = _verdicts(rows, options, out)
    reached = max((r["sim_s"] for r in rows if r["sim_s"] is not None), default=0.0)
    doc.update(scenario=sc.name, soak_scenario=str(out / "soak_scenario.yaml"), mode=options.mode,
               simulated_s=soaked.duration_s if not summary.interrupted else reached,
               planned_s=soaked.duration_s, wall_s=round(time.monotonic() - started, 1),
               interrupted=summary.interrupted, options=_options_doc(options), samples=rows,
               cpu_per_simulated_s=cpu_per_simulated_second(rows))
    doc["flat"] = not summary.interrupted and doc["complete"] and all(
        v["flat"] for part in ("memory", "lateness") for v in doc[part].values())
    (out / "soak.json").write_text(json.dumps(doc, indent=1))
    draw_soak(doc, out / "soak.png")
    return doc


def _verdicts(rows: list[dict], options: SoakOptions, out: Path) -> dict:
    lost: dict = {}
    if RunDir(out).report(RECORDER).exists():
        lost = {t: {"published": p, "recorded": r} for t, (p, r) in message_shortfall(out).items()}
    return {"memory": memory_verdicts(rows, options.settle_s),
            "lateness": lateness_verdicts(rows, options.settle_s) if options.mode == "realtime" else {},
            "lost": lost, "complete": RunDir(out).report(RECORDER).exists() and not lost,
            "bag_files": sorted(p.name for p in RunDir(out).bag.glob("*.mcap"))}


def _options_doc(options: SoakOptions) -> dict:
    return {k: getattr(options, k) for k in ("minutes", "mode", "interval_s", "settle_s", "max_bag_mb",
                                             "fault_storm_s", "fault_group", "fault_seed")}


def soak_lines(doc: dict) -> list[str]:
    """The soak's verdict in a few lines, for the console."""
    lines = []
    for name, v in sorted(doc["memory"].items()):
        lines.append(f"  {'ok ' if v['flat'] else 'BAD'} {name}: memory {v['settled_mb']:.1f} -> {v['max_mb']:.1f} MB "
                     f"({100 * v['growth']:+.1f} % after settling)")
    for name, v in sorted(doc["lateness"].items()):
        lines.append(f"  {'ok ' if v['flat'] else 'BAD'} {name}: p99 lateness {v['first_quarter_p99_ms']:.2f} ms "
                     f"(first quarter) -> {v['last_quarter_p99_ms']:.2f} ms (last)")
    lost = doc["lost"]
    lines.append("  ok  every published message is in the bag" if doc["complete"] else
                 f"  BAD lost: {lost}" if lost else "  BAD the recorder left no report")
    lines.append(f"  bag: {len(doc['bag_files'])} files; soak.json and soak.png in the run directory")
    verdict = "interrupted" if doc["interrupted"] else "flat" if doc["flat"] else "NOT flat"
    lines.append(f"{doc['scenario']}: soak {verdict}: {doc['simulated_s']:g} s simulated in "
                 f"{doc['wall_s'] / 60:.1f} min")
    return lines


__all__ = ["SoakError", "SoakOptions", "soak", "soak_lines", "soak_scenario"]
