"""An agent's live parameter changes (``ros2 param set``, ``scripts/el ctl``): the paper's gains
(LIVE_GAINS) and the live parameters of a plugin law (``law.NAME``, el_core.control_laws), checked
all together, used from the agent's next step, journaled with that step and published on
/el/agent_<i>/gains, so that the recording and the reference run replay them
(el_experiment.reference.GainChange.recorded)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from el_core.control_laws import ControlLaw, LawError, check_live_values
from el_core.node_config import LAW_PREFIX, LIVE_GAINS, gains_from, law_values_of, live_gains_reason
from el_msgs_shim.errors import Unauthenticated
from el_msgs_shim.operator import TOKEN_PARAMETER


def live_law_names(law: ControlLaw | None) -> tuple[str, ...]:
    """The ROS names (``law.NAME``) of the law's live parameters; () for the paper's laws."""
    return tuple(f"{LAW_PREFIX}{p.name}" for p in type(law).parameters if p.live) if law is not None else ()


def _refused(node, why: str) -> SetParametersResult:
    node.get_logger().warning(f"refused: {why}")
    return SetParametersResult(successful=False, reason=why)


def _requested(node, params, law: ControlLaw | None) -> tuple[dict[str, Any], dict[str, float]] | str:
    """The gains and law values after ``params``, or why they cannot be used."""
    live_law = live_law_names(law)
    values = {n: node.get_parameter(n).value for n in (*LIVE_GAINS, *live_law)}
    for p in params:
        if p.name not in values:
            return f"{p.name} cannot change while the agent runs"
        values[p.name] = p.value
    why = live_gains_reason(values)
    if why is not None:
        return why
    law_values: dict[str, float] = {}
    if law is not None and live_law:
        try:
            law_values = check_live_values(law.name, {n[len(LAW_PREFIX):]: values[n] for n in live_law})
        except LawError as exc:
            return f"{LAW_PREFIX}{exc}"
    return values, law_values


def on_set_parameters(node, law: ControlLaw | None, params) -> SetParametersResult:
    """A live change (all of its parameters or none), from the agent's next step on; ``node`` is the
    AgentNode, ``law`` its plugin law or None."""
    try:
        nonce = node.seals.admitted(params)
    except Unauthenticated as exc:
        node.warn("operator", f"refused an operator's change: {exc}")
        return SetParametersResult(successful=False, reason=str(exc))
    params = [p for p in params if p.name != TOKEN_PARAMETER]
    requested = _requested(node, params, law)
    if isinstance(requested, str):
        return _refused(node, requested)
    if node.stopping or node.core.k >= node.steps:
        return _refused(node, "the run is over: no step is left to use new gains")
    values, law_values = requested
    k = node.driver.set_gains(*gains_from(values), law_values)
    change = {"k": k, "t_s": k * node.period_ns / 1e9, **{n: values[n] for n in LIVE_GAINS},
              **{f"{LAW_PREFIX}{n}": v for n, v in law_values.items()}, "changed": [p.name for p in params],
              **({"nonce": nonce} if nonce else {})}
    node.gain_changes.append(change)
    if node.journal is not None:
        try:
            node.journal.append_gain_change(change)
        except OSError as exc:
            node.fail_on_disk(exc, node.journal.gains_path)
    node.gains_pub.publish(node.gains_message(k, change))
    node.get_logger().info(f"gains from step {k} (t = {change['t_s']:g} s) on: "
                           + ", ".join(f"{p.name} = {p.value!r}" for p in params))
    return SetParametersResult(successful=True)


def resume_gains(node, last: Mapping[str, Any]) -> None:
    """A restarted agent takes again the last change its journal holds: in its core, and as its
    parameters' values (what ``ros2 param get`` then says)."""
    node.core.set_gains(*gains_from(last))
    node.core.set_law_values(law_values_of(last))
    node.mu = last["mu"]
    names = (*LIVE_GAINS, *(key for key in last if key.startswith(LAW_PREFIX)))
    node.set_parameters([Parameter(n, value=last[n]) for n in names])
