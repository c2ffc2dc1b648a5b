"""The scenario's ``controller`` block: the paper's gains, or a plugin law and its parameters
(el_core.control_laws), checked with one-line errors naming the field."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from el_core.control_laws import PAPER_LAWS, LawChoice, LawError, check_values, law_class
from el_core.controller import ControllerGains
from el_core.models.urdf import UrdfModel
from el_experiment.fields import Fields

PAPER_KEYS = {"mu", "eta", "beta", "epsilon"}
PLUGIN_MU = 1.5
"""mu of the ControllerGains a plugin law's scenario carries: only the paper's laws read it (the
reduction of the G_A samples); a plugin reads those samples as they came."""


def parse_controller(c: Fields, spec: Any) -> tuple[ControllerGains, LawChoice | None]:
    """(the paper's gains, None) for the paper's laws (``type`` sign or continuous, or none:
    epsilon chooses); (placeholder gains, the plugin's choice) for any other registered type."""
    if isinstance(spec, dict) and spec.get("type") not in (None, *PAPER_LAWS):
        return _plugin(c, spec)
    ctl = c.mapping(spec, "controller", PAPER_KEYS | {"type"}, {"mu", "eta", "beta"})
    eps = ctl.get("epsilon")
    kind = ctl.get("type")
    if kind == "sign" and eps is not None:
        raise c.fail("controller.epsilon", "the sign law has no epsilon (type: continuous has)")
    if kind == "continuous" and eps is None:
        raise c.fail("controller.epsilon", "type: continuous needs epsilon")
    gains = ControllerGains(mu=c.ranged(ctl["mu"], "controller.mu", "mu"),
                            eta=c.ranged(ctl["eta"], "controller.eta", "eta"),
                            beta=c.ranged(ctl["beta"], "controller.beta", "beta"),
                            epsilon=None if eps is None else c.ranged(eps, "controller.epsilon", "epsilon"))
    return gains, None


def _plugin(c: Fields, spec: dict) -> tuple[ControllerGains, LawChoice]:
    name = spec["type"]
    if not isinstance(name, str):
        raise c.fail("controller.type", f"must be a controller's name, got {name!r}")
    try:
        law_class(name)
    except LawError as exc:
        raise c.fail("controller.type", str(exc)) from None
    given = {k: v for k, v in spec.items() if k != "type"}
    try:
        values = check_values(name, given)
    except LawError as exc:
        field, _, why = str(exc).partition(": ")
        raise c.fail(f"controller.{field}", why) from None
    return ControllerGains(PLUGIN_MU, 0.0, 0.0), LawChoice(name, tuple(sorted(values.items())))


def check_law_models(c: Fields, law: LawChoice | None, agents: Sequence[Any]) -> None:
    """A law that needs a model gets each agent's nominal URDF: an agent without one (the
    closed-form two-link arm) is refused in one line naming the law and the agent."""
    if law is None or not law_class(law.type).needs_model:
        return
    for a in agents:
        if not isinstance(a.model, UrdfModel):
            raise c.fail("controller.type", f"{law.type} uses each agent's nominal model, a URDF; agent {a.agent_id} "
                         "is a closed-form arm (the paper's arms as URDF: scenarios/robots/paper_urdf.yaml)")
