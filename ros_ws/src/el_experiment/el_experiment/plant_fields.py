"""The scenario's plant fields of an agent: its actuators' ratings, its engine and its control
period (the checks of el_experiment.scenario for them)."""
from __future__ import annotations

from dataclasses import replace
from typing import Any

from el_core.follower import ENGINES, AgentSpec, plant_period
from el_core.models import EulerLagrangeModel, ModelError
from el_core.models.urdf import UrdfModel
from el_core.outside_plant import PROCESSES
from el_core.params import NS_PER_S
from el_experiment.fields import Fields

LIMITS = ("urdf", "none")
PLANT_KEYS = {"engine", "process"}
TEAM_PLANT = ("model", "node")


def parse_plant(c: Fields, spec: Any, f: str, default: tuple[str, str]) -> tuple[str, str]:
    """The engine and the process a ``plant:`` mapping names (each ``default``'s without)."""
    if spec is None:
        return default
    spec = c.mapping(spec, f, PLANT_KEYS, set())
    engine, process = spec.get("engine", default[0]), spec.get("process", default[1])
    if engine not in ENGINES:
        raise c.fail(f + ".engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    if process not in PROCESSES:
        raise c.fail(f + ".process", f"must be one of {', '.join(PROCESSES)}, got {process!r}")
    return engine, process


def control_steps(c: Fields, value: Any, field: str, period_ns: int, physics_ns: int) -> int:
    """Physics steps per control period: ``value`` [s] a multiple of the physics step that
    divides the communication period."""
    seconds = c.number(value, field, positive=True)
    ns = round(seconds * NS_PER_S)
    if abs(ns - seconds * NS_PER_S) > 1e-3 or ns % physics_ns or period_ns % ns:
        raise c.fail(field, f"{seconds} s must be a whole number of physics steps ({physics_ns / NS_PER_S:g} s) "
                     f"that divides the communication period ({period_ns / NS_PER_S:g} s)")
    return ns // physics_ns


def with_plant(c: Fields, agent: AgentSpec, plant: tuple[str, str, int], fields: tuple[str, str, str]
               ) -> AgentSpec:
    """``agent`` on the engine, process and control period ``plant`` names, checked: MuJoCo
    takes URDF models it can load, and a held torque or a plant outside the agent needs a URDF
    model."""
    engine, process, steps = plant
    if process != "node" and not isinstance(agent.model, UrdfModel):
        raise c.fail(fields[2], f"{process}: a plant outside the agent needs a URDF model (the paper's arms as "
                     "URDF: scenarios/robots/urdf)")
    if engine == "mujoco":
        try:
            plant_period(agent.model, agent.disturbance, agent.effort_limit, engine, 1e-4)
        except ModelError as exc:
            raise c.fail(fields[0], str(exc)) from exc
    if steps > 1 and not isinstance(agent.model, UrdfModel):
        raise c.fail(fields[1], "a control period longer than the physics step needs "
                     "a URDF model (the two-link arm's torque is fresh at every physics step; the paper's arms as "
                     "URDF: scenarios/robots/urdf)")
    return replace(agent, engine=engine, process=process, control_steps=steps)


def parse_effort_limit(c: Fields, item: dict, f: str, model: EulerLagrangeModel) -> tuple[float, ...] | None:
    """The agent's actuator ratings [N m]: ``effort_limit`` if given; else, with ``limits: urdf``
    (the default of a URDF or a shipped robot), the URDF's ``<limit effort>``; else none (the
    default of the two-link arm of Table I, whose paper gives no rating)."""
    default = "urdf" if isinstance(model, UrdfModel) else "none"
    mode = item.get("limits", default)
    if mode not in LIMITS:
        raise c.fail(f + ".limits", f"must be one of {', '.join(LIMITS)}, got {mode!r}")
    if "effort_limit" in item:
        if mode == "none" and "limits" in item:
            raise c.fail(f + ".effort_limit", "goes with limits: urdf (or no limits key), not limits: none")
        values = c.vector(item["effort_limit"], f + ".effort_limit", model.dof)
        return tuple(c.number(x, f"{f}.effort_limit[{k}]", positive=True) for k, x in enumerate(values))
    if mode == "none":
        return None
    if not isinstance(model, UrdfModel):
        raise c.fail(f + ".limits", "urdf: the two-link arm has no URDF; give effort_limit, one rating per joint")
    try:
        return model.effort_limits()
    except ModelError as exc:
        raise c.fail(f + ".limits", str(exc)) from exc
