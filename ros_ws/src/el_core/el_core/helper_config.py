"""The parameters of the nodes that take no steps: the recorder, the watch of a run split over
machines, the events node and the Foxglove bridge.

Each is one frozen dataclass whose fields are the node's ROS parameters, each name written once:
the node declares ``Config.table()`` (el_msgs_shim.params.declare_all) and reads its values back
with ``Config.from_parameters``; the launcher writes ``Config(...).parameters()`` into the node's
params file. A list parameter is a tuple in the dataclass.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

from el_core.node_config import ParamSpec

C = TypeVar("C", bound="HelperConfig")

RECORDER_PROGRESS_EVERY = 5
"""Lockstep: steps between the recorder's progress reports (the leader paces on them)."""


def _p(default: Any, description: str, low: float | None = None, high: float | None = None) -> Any:
    return field(default=default, metadata={"description": description, "low": low, "high": high})


def _ros(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _python(value: Any) -> Any:
    # rclpy gives an array parameter as a list or an array.array.
    return tuple(value) if hasattr(value, "__iter__") and not isinstance(value, (str, bytes)) else value


@dataclass(frozen=True)
class HelperConfig:
    """A node's parameters as a dataclass (see the module's docstring)."""

    @classmethod
    def table(cls) -> tuple[ParamSpec, ...]:
        """The ParamSpecs the node declares, in field order."""
        return tuple(ParamSpec(f.name, _ros(f.default), **f.metadata) for f in fields(cls))

    @classmethod
    def from_parameters(cls: type[C], values: Mapping[str, Any]) -> C:
        """The config of ``values`` (name -> value, a list or array where the field is a tuple)."""
        return cls(**{f.name: _python(values[f.name]) for f in fields(cls)})

    def parameters(self) -> dict[str, Any]:
        """name -> value, as a params file holds them."""
        return {f.name: _ros(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class RecorderConfig(HelperConfig):
    """The recorder (el_recorder.recorder_node)."""

    mode: str = _p("lockstep", "lockstep (report progress for pacing) or realtime")
    scenario: str = _p("", "Scenario file of the run; its text goes into the bag (metadata 'el_scenario')")
    scenario_origin: str = _p("", "The scenario file the relative paths in it resolve from, recorded as its path "
                              "(a run's copy changed by --set: the file it came from; '': scenario itself)")
    duration_s: float = _p(0.0, "Run length [s] (the scenario's, or the --duration cut)", 0.0, 1e6)
    bag_dir: str = _p("bag", "Bag directory to write (rosbag2 layout)")
    agent_ids: tuple[int, ...] = _p((1,), "Agents whose samples the progress report covers")
    communication_period_s: float = _p(1e-3, "Sample period h [s]", 1e-6, 10.0)
    progress_every_steps: int = _p(RECORDER_PROGRESS_EVERY, "Lockstep: publish progress every this many steps",
                                   1, 100000)
    discovery_period_s: float = _p(0.05, "How often to look for new topics [s]", 1e-3, 10.0)
    flush_period_s: float = _p(0.5, "Close and write the open chunk at least this often [s]", 0.01, 60.0)
    end_grace_s: float = _p(0.5, "Once every publisher is gone, wait this long, then stop [s]", 0.0, 60.0)
    compression: str = _p("zstd", "Chunk compression: zstd or none")
    max_bagfile_size: int = _p(0, "Split the bag: begin the next file once one reaches this many bytes "
                                  "(0: one file), as rosbag2's max_bagfile_size", 0, 2 ** 62)
    report_path: str = _p("", "File to write the per-topic counts to (JSON)")


@dataclass(frozen=True)
class WatchConfig(HelperConfig):
    """The watch of a run split over machines (el_recorder.watch_node)."""

    mode: str = _p("lockstep", "lockstep or realtime")
    recorded: bool = _p(True, "The run has a recorder (its progress is the run's)")
    run_nodes: tuple[str, ...] = _p(("leader",), "Every node of the run, on any machine")
    communication_period_s: float = _p(1e-3, "Sample period h [s]", 1e-6, 10.0)
    progress_path: str = _p("watch.progress", "Where to write the run's progress [s]")
    graph_path: str = _p("watch.graph", "Where to write the run's nodes seen (JSON)")
    clock_path: str = _p("watch.clock", "Realtime: where to write this clock's offset against the leader's (JSON)")
    write_period_s: float = _p(0.25, "How often to write both files [s]", 0.01, 60.0)


@dataclass(frozen=True)
class EventsConfig(HelperConfig):
    """The node that publishes the launcher's events (el_recorder.events_node)."""

    events_path: str = _p("events.jsonl", "The launcher's event log to publish (JSON lines)")
    report_path: str = _p("", "File to write the count of published events to (JSON)")
    poll_period_s: float = _p(0.05, "How often to look for new events [s]", 1e-3, 10.0)


@dataclass(frozen=True)
class BridgeConfig(HelperConfig):
    """The Foxglove bridge (el_foxglove.bridge_node). Its port by default is the one the Foxglove
    app's "Open connection" proposes."""

    host: str = _p("127.0.0.1", "Address the WebSocket server listens on")
    port: int = _p(8765, "TCP port of the WebSocket server (0: any free one)", 0, 65535)
    mode: str = _p("lockstep", "lockstep: serve /clock's simulated time; realtime: the wall clock")
    discovery_period_s: float = _p(0.1, "How often to look for new topics at first [s]; the period doubles, "
                                        "up to 2 s, while none appears", 1e-3, 10.0)
    report_path: str = _p("", "File to write the count of forwarded messages to (JSON)")
    layout_path: str = _p("", "File to write the run's Foxglove layout to (JSON)")
    watch_pids: tuple[int, ...] = _p((0,), "Serve until these processes are gone (0: none)", 0, 2 ** 31 - 1)
    agent_ids: tuple[int, ...] = _p((0,), "The run's agents (for the layout)", 0, 10 ** 6)
    world_cell: float = _p(2.86, "Distance between two arm bases [m] (for the layout)", 1e-6, 1e6)
    joints: int = _p(2, "Joints of each agent (for the layout's error plots)", 1, 64)
