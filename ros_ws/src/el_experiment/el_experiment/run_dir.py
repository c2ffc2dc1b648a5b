"""A run's directory: the one place that knows its layout. Free of ROS.

Every file a run writes or reads lives under one directory, DIR, laid out as follows (the user
guide, "Run directory", says what each holds)::

    DIR/run.json                    the launcher's record: domain, pids, start, epoch
    DIR/metrics.json                the run's metrics and claims
    DIR/samples.npz, scenario.yaml  a reference run's series and its scenario
    DIR/events.jsonl                the deployment's events, a JSON object a line
    DIR/timeline.json               the faults and restarts, for the analysis
    DIR/network.json                a deployed run's hosts and links
    DIR/foxglove-layout.json        the Foxglove layout of a run served live
    DIR/bag/                        the recording (rosbag2 layout)
    DIR/logs/<node>.log             each node's output
    DIR/params/<node>.yaml          each node's ROS params file; the run's Fast DDS profiles
    DIR/params/run-file.json        the run file of a one-machine run (its key)
    DIR/reports/<node>.json         each node's last word: counts, usage, timing
    DIR/samples/agent_<i>.npz       what agent i sent, written at its end
    DIR/samples/<node>.journal      what a node sent, appended as it goes (restarts)
    DIR/samples/agent_<i>.gains.jsonl  agent i's live gain changes, beside its journal
    DIR/samples/<node>.progress     an agent's simulated time [s]
    DIR/samples/leader.start        the realtime epoch of t = 0 [ns]
    DIR/samples/watch.*             what this machine's watch sees: progress, graph, clock
    DIR/status/<node>.json          a soak's samples of each node
    DIR/report/                     the analysis: metrics.json, figures, report.md/.html

The nodes are handed their paths as parameters, so this type is the launcher's, the analysis'
and the tests'; a node never builds a path of its own.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["RunDir"]


class RunDir:
    """The directory ``root`` of one run, and every path in it.

    Parameters
    ----------
    root : str or os.PathLike
        The run's directory (``--out``).
    """

    __slots__ = ("root",)

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunDir) and other.root == self.root

    def __hash__(self) -> int:
        return hash(self.root)

    def __repr__(self) -> str:
        return f"RunDir({str(self.root)!r})"

    # -- folders -------------------------------------------------------------------------------
    @property
    def bag(self) -> Path:
        return self.root / "bag"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    @property
    def params(self) -> Path:
        return self.root / "params"

    @property
    def reports(self) -> Path:
        return self.root / "reports"

    @property
    def samples(self) -> Path:
        return self.root / "samples"

    @property
    def status(self) -> Path:
        return self.root / "status"

    @property
    def analysis(self) -> Path:
        """DIR/report/: what ``scripts/el analyze`` writes."""
        return self.root / "report"

    def make(self) -> None:
        """The folders every run writes to, created."""
        for folder in (self.logs, self.params, self.reports, self.samples):
            folder.mkdir(parents=True, exist_ok=True)

    # -- the launcher's files ------------------------------------------------------------------
    @property
    def run_info(self) -> Path:
        return self.root / "run.json"

    @property
    def metrics(self) -> Path:
        return self.root / "metrics.json"

    @property
    def reference_samples(self) -> Path:
        """A reference run's series (el_experiment.samples.Trajectories.save)."""
        return self.root / "samples.npz"

    @property
    def scenario_copy(self) -> Path:
        """A reference run's copy of the scenario it ran."""
        return self.root / "scenario.yaml"

    @property
    def events(self) -> Path:
        return self.root / "events.jsonl"

    @property
    def timeline(self) -> Path:
        return self.root / "timeline.json"

    @property
    def network(self) -> Path:
        return self.root / "network.json"

    @property
    def foxglove_layout(self) -> Path:
        return self.root / "foxglove-layout.json"

    @property
    def run_file(self) -> Path:
        return self.params / "run-file.json"

    def read_run_info(self) -> dict[str, Any]:
        """DIR/run.json; raises OSError or ValueError when it is missing or not a JSON object."""
        doc = json.loads(self.run_info.read_text())
        if not isinstance(doc, dict):
            raise ValueError(f"{self.run_info}: not a JSON object")
        return doc

    def write_run_info(self, doc: dict[str, Any]) -> None:
        """DIR/run.json, written whole and then renamed: a reader never sees half of it."""
        tmp = self.run_info.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        tmp.replace(self.run_info)

    # -- per node ------------------------------------------------------------------------------
    def log(self, node: str) -> Path:
        return self.logs / f"{node}.log"

    def params_file(self, node: str) -> Path:
        return self.params / f"{node}.yaml"

    def profile(self, name: str) -> Path:
        """A Fast DDS profile the launcher writes for the run (``name`` without .xml)."""
        return self.params / f"{name}.xml"

    def report(self, node: str) -> Path:
        return self.reports / f"{node}.json"

    def status_of(self, node: str) -> Path:
        return self.status / f"{node}.json"

    def journal(self, node: str) -> Path:
        return self.samples / f"{node}.journal"

    def resumable(self) -> list[Path]:
        """Every file a node started again resumes from (the journals, an agent's gain changes
        beside its journal, the leader's epoch): a fresh start into this directory removes them."""
        found = [*self.samples.glob("*.journal"), *self.samples.glob("*.gains.jsonl"), self.leader_start]
        return sorted(p for p in found if p.exists())

    def progress(self, node: str) -> Path:
        return self.samples / f"{node}.progress"

    def agent_samples(self, agent_id: int) -> Path:
        return self.samples / f"agent_{agent_id}.npz"

    # -- the leader's and the watch's files ----------------------------------------------------
    @property
    def leader_start(self) -> Path:
        return self.samples / "leader.start"

    @property
    def watch_progress(self) -> Path:
        return self.samples / "watch.progress"

    @property
    def watch_graph(self) -> Path:
        return self.samples / "watch.graph"

    @property
    def watch_clock(self) -> Path:
        return self.samples / "watch.clock"
