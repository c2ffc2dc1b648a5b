"""The Foxglove layout of a run, free of ROS: the same topics live (the bridge serves them under
their ROS names and types) and in a recorded bag, so one layout opens both.

Panels: the arms, their leader ghosts and the edges in force in 3-D (``/el/agent_<i>/arm``);
each agent's tracking error q_i - q0 and observer error r_hat_i - q0 per joint against the
sample time (``/el/agent_<i>/errors``, header stamp); the topology announcements, the run's
events and the nodes' log.
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import foxglove.layouts as fl

SERVED = re.compile(r"^/el/agent_\d+/(arm|errors|gains)$|^/el/(topology|events)$|^/rosout$")
"""The topics the bridge serves: the drawing, the errors and the gains of each agent, the
topology, the events and the log; never a sample stream (1/h messages each, too many to forward
without slowing a lockstep run)."""

COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf")


def served(topic: str) -> bool:
    return SERVED.match(topic) is not None


def _errors_plot(agent_ids: Sequence[int], joints: int, offset: int, title: str) -> fl.PlotPanel:
    series = [fl.PlotSeries(value=f"/el/agent_{i}/errors.position[{offset + j}]", label=f"agent {i} joint {j + 1}",
                            color=COLOURS[(i - 1) % len(COLOURS)], timestamp_method="headerStamp",
                            line_style="solid" if j == 0 else "dashed")
              for i in agent_ids for j in range(joints)]
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True, legend_display="left",
                                                          y_axis_label="rad", x_axis_label="t [s]"))


def run_layout(agent_ids: Sequence[int], joints: int, cell: float) -> fl.Layout:
    """The layout of a run of agents ``agent_ids`` with ``joints`` joints each, their bases
    ``cell`` [m] apart (el_core.scene.World)."""
    camera = fl.ThreeDeeCameraState(perspective=False, distance=2.5 * cell * max(len(agent_ids), 2), phi=0.0,
                                    target=(cell * (max(agent_ids) - 1) / 2, -cell, 0.0))
    topics: dict[str, Any] = {f"/el/agent_{i}/arm": fl.BaseRendererRosMarkerTopicSettings(visible=True)
                              for i in agent_ids}
    scene = fl.ThreeDeePanel(title="arms, leader ghosts (grey), G_A (orange) and G_B (green) in force",
                             config=fl.ThreeDeeConfig(follow_tf="world", topics=topics, camera_state=camera))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_errors_plot(agent_ids, joints, 0, "tracking error q_i - q0")),
        fl.SplitItem(content=_errors_plot(agent_ids, joints, joints, "observer error r_hat_i - q0")),
    ])
    text = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=fl.RawMessagesPanel(title="topology announcements",
                                                 config=fl.RawMessagesConfig(topic_path="/el/topology"))),
        fl.SplitItem(content=fl.RawMessagesPanel(title="events (deployed runs)",
                                                 config=fl.RawMessagesConfig(topic_path="/el/events"))),
        fl.SplitItem(content=fl.LogPanel(title="log")),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=plots)])),
        fl.SplitItem(proportion=1, content=text),
    ]))


def topics_of(layout_json: dict) -> set[str]:
    """Every topic a layout (its JSON) names, found anywhere in it: what a source must carry."""
    out: set[str] = set()

    def walk(node) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "topics" and isinstance(value, dict):
                    out.update(value)
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)
        elif isinstance(node, str) and node.startswith("/"):
            out.add(re.split(r"[.\[{]", node, maxsplit=1)[0])
    walk(layout_json)
    return out
