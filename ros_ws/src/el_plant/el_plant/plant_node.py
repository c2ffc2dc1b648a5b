"""The plant node of agent i: its arm (el_core.outside_plant.HeldPlant) on ros2_control's topics.

Lockstep (docs/protocol.md, "The lockstep plant protocol"): it publishes joint_states for
control step n, stamped t_n; it integrates one control period under the command that answers
that stamp and publishes n + 1; while no command comes it sends its latest state again every
``repeat_s``. A command for an earlier step that equals the one it took then (a restarted
agent computes it again) is answered with the state that followed, from its journal.

Realtime: from the epoch of /el/start on, it integrates each control period under the latest
command (zero before the first; a held command, as a robot's effort controller holds it, for at
most ``command_timeout_periods`` control periods after it came, then zero effort: a driver's
watchdog) and publishes the state, stamped on the wall clock.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header

from el_core.clock import wall_clock_ns
from el_core.outside_plant import HeldPlant, PlantJournal, PlantState
from el_core.plant_config import PLANT_PARAMETERS, PlantConfig
from el_msgs_shim import conventions as cv
from el_msgs_shim import plant_topics as pt
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.checks import MessageChecks
from el_msgs_shim.errors import MessageError
from el_msgs_shim.params import ThrottledWarning, declare_all
from el_msgs_shim.runtime import Finishable, process_usage, spin_node


class PlantNode(MessageChecks, Finishable, Node):
    """Agent i's arm: takes effort commands, publishes joint states."""

    def __init__(self) -> None:
        super().__init__("plant")
        cfg = self.cfg = PlantConfig.from_parameters(declare_all(self, PLANT_PARAMETERS))
        a = cfg.agent
        self.agent_id, self.names = a.agent_id, a.model.joint_names
        self.plant = HeldPlant(a, cfg.period_s, cfg.substeps)
        self.last_n = cfg.steps * self.plant.per_period
        self.control_ns = cfg.control_period_ns
        self.auth = Authenticator(os.environ.get(cv.RUN_KEY_ENV) or None)
        self.warn = ThrottledWarning(self.get_logger(), time.monotonic_ns)
        self.exit_code = 0
        self.journal = (PlantJournal(Path(cfg.journal_path), a.model.dof, 4 * self.plant.per_period + 8)
                        if cfg.journal_path else None)
        resumed = self.journal.last if self.journal else None
        if resumed is not None:
            self.plant.resume(resumed)
            self.get_logger().info(f"resuming from control step {resumed.n}")
        self.resumed_from = resumed.n if resumed is not None else None
        self.epoch_ns = cfg.start_wall_ns if cfg.mode == "realtime" else 0
        self.command = (0.0,) * a.model.dof     # realtime: held until the next command, or the timeout
        self.command_at_ns = 0
        self.counts = {"commands": 0, "states": 0, "replayed": 0, "conflicting_commands": 0, "repeats": 0,
                       "timed_out_periods": 0}
        self.sent_at = time.monotonic()
        self.published_n = -1
        self.state_pub = self.create_publisher(JointState, pt.joint_states_topic(self.agent_id),
                                               pt.plant_writer_qos(self.plant.per_period))
        # Made once joint_states has its readers (the agent, the recorder): the agent waits for this
        # reader before its sample 0, so the run starts only when no state can go unrecorded.
        self.command_sub: Subscription | None = None
        if cfg.mode == "realtime":
            self.create_subscription(Header, cv.START_TOPIC, self.on_start, cv.START_QOS, raw=True)
            self.tick_timer = None
        self.create_timer(0.01, self.poll)

    # -- lockstep --
    def publish_state(self, state: PlantState) -> None:
        stamp = self.epoch_ns + state.n * self.control_ns if self.epoch_ns > 0 else state.n * self.control_ns
        self.state_pub.publish(pt.encode_plant_state(self.agent_id, stamp, self.names, state.q, state.dq,
                                                     state.effort, self.auth))
        self.counts["states"] += 1
        self.sent_at, self.published_n = time.monotonic(), state.n

    def poll(self) -> None:
        """The command reader once the states are read; in lockstep, the first state then, and
        again while unanswered."""
        read = self.state_pub.get_subscription_count() >= self.cfg.expected_subscribers
        if self.command_sub is None and read:
            self.command_sub = self.create_subscription(Float64MultiArray, pt.commands_topic(self.agent_id),
                                                        self.on_command, pt.PLANT_QOS)
        if self.cfg.mode == "realtime" or self.finished or self.stopping:
            return
        due = time.monotonic() - self.sent_at >= self.cfg.repeat_s or self.counts["states"] == 0
        if due and read:
            if self.counts["states"]:
                self.counts["repeats"] += 1
            self.publish_state(self.plant.state)

    def on_command(self, msg: Float64MultiArray) -> None:
        topic = pt.commands_topic(self.agent_id)
        try:
            label = msg.layout.dim[0].label if msg.layout.dim else ""
            stamp, tau = pt.decode_command(self.auth, self.agent_id, label, msg.data, len(self.names))
        except MessageError as exc:
            self.refuse(topic, exc)
            return
        self.counts["commands"] += 1
        if self.cfg.mode == "realtime":
            self.command, self.command_at_ns = tau, wall_clock_ns()
            return
        if stamp is None or stamp % self.control_ns:
            self.drop("malformed", f"on {topic}: a lockstep command names no control step's stamp ({label!r})")
            return
        self.take(stamp // self.control_ns, tau)

    def take(self, n: int, tau: tuple[float, ...]) -> None:
        state = self.plant.state
        if n == state.n and n < self.last_n:
            if not self.advance(tau):
                return
            self.publish_state(self.plant.state)
            if self.plant.state.n >= self.last_n:
                self.finish_after_acks([self.state_pub], recorded=self.cfg.recorded)
        elif n < state.n:
            earlier = self.journal.answer(n, tau) if self.journal else None
            if earlier is None:
                self.counts["conflicting_commands"] += 1
                self.drop("conflict", f"a command for step {n} that is not the one taken then (now at {state.n})")
            else:
                self.counts["replayed"] += 1
                self.publish_state(earlier)
        else:
            self.drop("ahead", f"a command for step {n}; the plant is at step {state.n}")

    def advance(self, tau: tuple[float, ...]) -> bool:
        """Integrate one control period under ``tau`` and journal the state; False (the node
        failing, one line) when the journal cannot be written."""
        state = self.plant.apply(tau)
        if self.journal is not None:
            try:
                self.journal.append(state, tau)
            except OSError as exc:
                self.fail(f"its journal {self.journal.path} cannot be written ({exc.strerror or exc})")
                return False
        return True

    # -- realtime --
    def on_start(self, msg: bytes) -> None:
        epoch = self.checked(cv.START_TOPIC, msg, cv.decode_start_bytes)
        if epoch is None or self.tick_timer is not None:
            return
        self.epoch_ns = self.epoch_ns if self.epoch_ns > 0 else epoch
        self.tick_timer = self.create_timer(self.control_ns / 1e9, self.tick)
        self.publish_state(self.plant.state)

    def tick(self) -> None:
        target = min((wall_clock_ns() - self.epoch_ns) // self.control_ns, self.last_n)
        while self.plant.state.n < target:
            if not self.advance(self.held_command(self.plant.state.n)):
                return
        if self.plant.state.n > self.published_n:
            self.publish_state(self.plant.state)
        if self.plant.state.n >= self.last_n and self.tick_timer is not None:
            self.tick_timer.cancel()
            self.finish_after_acks([self.state_pub], recorded=self.cfg.recorded)

    def held_command(self, n: int) -> tuple[float, ...]:
        """The effort over control period n: the latest command, or zero once it is older than
        the timeout at the period's start."""
        timeout = self.cfg.command_timeout_periods * self.control_ns
        if timeout and self.command_at_ns and self.epoch_ns + n * self.control_ns - self.command_at_ns > timeout:
            self.counts["timed_out_periods"] += 1
            return (0.0,) * len(self.command)
        return self.command

    def fail(self, text: str) -> None:
        if self.exit_code == 0:
            print(f"error: plant_{self.agent_id}: {text}: stopping at control step {self.plant.state.n}", flush=True)
        self.exit_code = 1
        self.finished = True

    def report(self) -> dict:
        # A repeated or replayed state is the same message again: the bag keeps it once.
        unique = self.counts["states"] - self.counts["repeats"] - self.counts["replayed"]
        return {"node": f"plant_{self.agent_id}", "published": {pt.joint_states_topic(self.agent_id): unique},
                "control_step": self.plant.state.n, "resumed_from_step": self.resumed_from, **self.counts,
                **self.refusals(), "usage": process_usage()}

    def on_shutdown(self) -> None:
        if self.journal is not None:
            self.journal.close()
        self.write_report(self.report(), self.cfg.report_path, on_error=lambda exc, path: self.fail(
            f"its report {path} cannot be written ({exc})"))


def main(args=None) -> None:
    raise SystemExit(spin_node(PlantNode, args))


if __name__ == "__main__":
    main()
