"""The parameters of a plant node (el_plant): the agent's plant half of AGENT_PARAMETERS, typed."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from el_core.follower import AgentSpec
from el_core.node_config import (
    AGENT_PARAMETERS,
    MODEL_PARAMETERS,
    ParamSpec,
    _effort_limit,
    _joint_vectors,
    _Timed,
    model_from,
    model_parameters,
)
from el_core.plant import SinusoidalDisturbance

_PLANT_NAMES = {"scenario", "mode", "duration_s", "communication_period_s", "start_wall_ns", "recorded", "agent_id",
                "substeps", "q0", "dq0", "disturbance.amplitude", "disturbance.frequency", "disturbance.phase",
                "effort_limit", "plant_engine", "control_steps", "journal_path", "report_path",
                *(p.name for p in MODEL_PARAMETERS)}
REPEAT_S = 0.5
"""A plant repeats its latest joint_states this often while no command for it comes (a lost
message, a reader matched late, a restarted agent)."""
COMMAND_TIMEOUT_PERIODS = 3
"""Realtime: a command is applied for at most this many control periods after it came; then
zero effort until the next (a robot driver's watchdog). A stalled controller's last torque, held
on, pumps a light arm to tens of rad/s within 0.1 s (measured: docs/protocol.md, "Plants")."""

PLANT_PARAMETERS = (
    *(p for p in AGENT_PARAMETERS if p.name in _PLANT_NAMES),
    ParamSpec("expected_subscribers", 1, "Readers joint_states must have before the first state goes out (the "
              "agent, and the recorder of a recorded run: the topic is volatile)", 1, 1000),
    ParamSpec("repeat_s", REPEAT_S, "Lockstep: the latest joint_states is sent again this often while no command "
              "answers it [s]", 0.01, 60.0),
    ParamSpec("command_timeout_periods", COMMAND_TIMEOUT_PERIODS, "Realtime: control periods a command is applied "
              "for before the plant applies zero effort until the next (0: held until the next, however late)",
              0, 1_000_000),
)


@dataclass(frozen=True)
class PlantConfig(_Timed):
    """Everything the plant node of agent i runs with (PLANT_PARAMETERS, typed)."""

    agent: AgentSpec
    mode: str
    duration_s: float
    period_s: float
    substeps: int
    scenario: str = ""
    start_wall_ns: int = 0
    recorded: bool = False
    journal_path: str = ""
    report_path: str = ""
    repeat_s: float = REPEAT_S
    expected_subscribers: int = 1
    command_timeout_periods: int = COMMAND_TIMEOUT_PERIODS

    @property
    def control_period_ns(self) -> int:
        """c [ns]: the communication period over the control periods in it."""
        return self.period_ns // (self.substeps // self.agent.control_steps)

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> PlantConfig:
        model = model_from(v)
        x = _joint_vectors(v, model.dof, ("q0", "dq0", "disturbance.amplitude", "disturbance.frequency",
                                          "disturbance.phase"))
        zero = (0.0,) * model.dof
        agent = AgentSpec(v["agent_id"], model, x["q0"], x["dq0"], zero, zero,
                          SinusoidalDisturbance(x["disturbance.amplitude"], x["disturbance.frequency"],
                                                x["disturbance.phase"]),
                          _effort_limit(v, model.dof), v["plant_engine"], v["control_steps"], "separate")
        return cls(agent, v["mode"], v["duration_s"], v["communication_period_s"], v["substeps"], v["scenario"],
                   v["start_wall_ns"], v["recorded"], v["journal_path"], v["report_path"], v["repeat_s"],
                   v["expected_subscribers"], v["command_timeout_periods"])

    def parameters(self) -> dict[str, Any]:
        """The values of PLANT_PARAMETERS that give this configuration."""
        a, d = self.agent, self.agent.disturbance
        return dict(scenario=self.scenario, mode=self.mode, duration_s=self.duration_s,
                    communication_period_s=self.period_s, start_wall_ns=self.start_wall_ns, recorded=self.recorded,
                    agent_id=a.agent_id, substeps=self.substeps, **model_parameters(a.model),
                    q0=list(a.q0), dq0=list(a.dq0),
                    **{"disturbance.amplitude": list(d.amplitude), "disturbance.frequency": list(d.frequency),
                       "disturbance.phase": list(d.phase)},
                    effort_limit=list(a.effort_limit) if a.effort_limit is not None else [0.0],
                    plant_engine=a.engine, control_steps=a.control_steps, journal_path=self.journal_path,
                    report_path=self.report_path, repeat_s=self.repeat_s,
                    expected_subscribers=self.expected_subscribers,
                    command_timeout_periods=self.command_timeout_periods)
