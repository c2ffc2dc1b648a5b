"""What an agent node wires beside its core: the plant boundary (``plant: {process: separate |
external}``: effort commands out on /el/agent_<i>/effort_controller/commands, joint states in from
/el/agent_<i>/joint_states; el_msgs_shim.plant_topics, docs/protocol.md "Plants") and a plugin
control law with its parameters (el_core.control_laws)."""
from __future__ import annotations

import time
from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from el_core.control_laws import ControlLaw, build_law, check_values, law_class
from el_core.drivers import StepDriver
from el_core.inbox import Inbox
from el_core.node_config import LAW_PREFIX
from el_core.outside_plant import OutsidePlantCore, PlantState
from el_core.plant_drivers import LockstepPlantDriver, RealtimePlantDriver
from el_msgs_shim import plant_topics as pt
from el_msgs_shim.errors import MessageError
from el_msgs_shim.params import declare

STALE_CONTROL_PERIODS = 5
"""Realtime: joint_states older than this many control periods are stale (zero effort is sent)."""
SILENT_PLANT_S = 10.0
"""An external plant that has sent no joint_states for this long while the agent waits for one
ends the run (exit 1), naming the agent and the topic."""


class PlantLink:
    """Commands out and joint states in, for ``node`` (an AgentNode): its ``auth`` tags the
    commands; a separate plant's states must carry the run's tag, an external one's are trusted.

    ``control_ns``: the control period [ns] (a lockstep state's stamp is its step n times it).
    """

    def __init__(self, node: Any, agent_id: int, names: tuple[str, ...], process: str, mode: str,
                 control_ns: int) -> None:
        self.node, self.agent_id, self.names, self.process, self.mode = node, agent_id, names, process, mode
        self.control_ns = control_ns
        self.topic = pt.joint_states_topic(agent_id)
        self.order = tuple(range(len(names)))          # the plant's name order, for the commands
        self.last_stamp_ns = -1
        self.first: PlantState | None = None
        self.heard_at = time.monotonic()
        self.last_tau: tuple[float, ...] = (0.0,) * len(names)
        self.sent = self.received = 0
        per_period = node.cfg.substeps // node.cfg.agent.control_steps
        self.pub = node.create_publisher(Float64MultiArray, pt.commands_topic(agent_id),
                                         pt.plant_writer_qos(per_period))
        self.sub = node.create_subscription(JointState, self.topic, self.on_state, pt.PLANT_QOS, raw=True)

    def matched(self) -> bool:
        """The plant reads the commands and writes the states; an external plant has also sent
        its first state (the run's initial state is the plant's)."""
        readers = 1 + (1 if self.node.cfg.recorded else 0)   # the plant, and the recorder: the topic is volatile
        ok = self.pub.get_subscription_count() >= readers and self.sub.get_publisher_count() > 0
        return ok and (self.process != "external" or self.first is not None)

    def send(self, n: int, tau: tuple[float, ...]) -> None:
        """The command of control step n: efforts in the plant's joint order, labelled with the
        stamp of the state it answers."""
        data = [0.0] * len(tau)
        for at, k in enumerate(self.order):
            data[at] = float(tau[k])
        msg = Float64MultiArray()
        stamp = n * self.control_ns
        msg.layout.dim = [MultiArrayDimension(label=pt.command_label(self.node.auth, self.agent_id, stamp, data),
                                              size=len(data), stride=len(data))]
        msg.data = data
        self.pub.publish(msg)
        self.last_tau = tau
        self.sent += 1

    def _decode(self, buf: bytes) -> pt.PlantReading:
        if self.process == "separate":
            self.node.auth.check(self.topic, buf)
        reading = pt.decode_plant_state(buf, self.names)
        if self.mode == "realtime" and reading.stamp_ns < self.last_stamp_ns:
            raise MessageError(f"stamp {reading.stamp_ns} ns goes back (the last was {self.last_stamp_ns} ns)")
        if self.mode == "lockstep" and reading.stamp_ns % self.control_ns:
            raise MessageError(f"lockstep stamp {reading.stamp_ns} ns is not a control step's "
                               f"(a multiple of {self.control_ns} ns)")
        return reading

    def on_state(self, buf: bytes) -> None:
        try:
            reading = self._decode(buf)
        except MessageError as exc:
            self.node.refuse(self.topic, exc)
            return
        self.received += 1
        self.heard_at = time.monotonic()
        self.last_stamp_ns = max(self.last_stamp_ns, reading.stamp_ns)
        self.order = reading.order
        # A plant that reports no effort: the agent's own last command stands for it.
        effort = reading.effort or self.last_tau
        n = reading.stamp_ns // self.control_ns if self.mode == "lockstep" else 0
        state = PlantState(n, reading.q, reading.dq, effort)
        if self.first is None:
            self.first = state
        self.node.driver.on_plant(state, reading.stamp_ns)

    def silence(self, k: int, steps: int) -> str | None:
        """Why the run cannot go on: an external plant silent for SILENT_PLANT_S while the agent
        waits for it (step ``k`` of ``steps``), or None."""
        if self.process != "external" or k >= steps or time.monotonic() - self.heard_at <= SILENT_PLANT_S:
            return None
        return (f"no joint_states on {self.topic} for {SILENT_PLANT_S:g} s: the external plant sends nothing (at "
                f"step {k}; the samples so far are in the bag)")

    def initial_state(self, core: OutsidePlantCore) -> None:
        """An external plant's first state is the run's initial state (sample 0 records it)."""
        if self.process == "external" and self.first is not None:
            core.set_initial_state(self.first.q, self.first.dq)

    def report(self, sent_again: int) -> dict:
        """What went out on the commands topic, less the commands sent again (the same message)."""
        return {pt.commands_topic(self.agent_id): self.sent - sent_again}


def plant_driver(node: Any, core: OutsidePlantCore, link: PlantLink) -> StepDriver:
    """The step driver of an agent node whose plant is outside it (el_core.plant_drivers)."""
    cfg = node.cfg
    if node.mode == "realtime":
        return RealtimePlantDriver(core, node.steps, node.mu, node.publish, node.finish, node.period_ns,
                                   cfg.stale_periods, cfg.start_wall_ns, link.send, STALE_CONTROL_PERIODS,
                                   lambda text: node.warn("stale plant", f"{link.topic}: {text}"),
                                   rejoin=node.resumed_from is not None)
    return LockstepPlantDriver(core, node.steps, node.mu, node.publish, node.finish,
                               Inbox(node.agent_id, node.period_ns, node.horizon, next_step=core.k, delay=cfg.delay),
                               link.send)


def declared_law(node: Any, cfg: Any) -> ControlLaw | None:
    """The plugin law of ``cfg`` (AgentConfig), its parameters declared on ``node`` as law.NAME
    with their ranges and units (``ros2 param describe`` shows them); None for the paper's."""
    if cfg.law is None:
        return None
    cls = law_class(cfg.law.type)
    values = {p.name: declare(node, f"{LAW_PREFIX}{p.name}", float(p.default), f"{p.description} [{p.unit}]",
                              p.low, p.high, live=p.live) for p in cls.parameters}
    choice = cfg.law.with_values(check_values(cfg.law.type, values))
    node.get_logger().info(f"controller {choice.type} ({cls.citation})" + (", with its nominal model"
                                                                           if cls.needs_model else ""))
    return build_law(choice, cfg.agent.model.dof, cfg.agent.model)
