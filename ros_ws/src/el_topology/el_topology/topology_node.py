"""The topology manager's ROS 2 node: decides which G_A and G_B edges exist and publishes each
change on /el/topology with the time from which, and until which, it holds; offers services to
change them while the run goes (an operator's requests, :mod:`el_core.announcer`).

Lockstep: it follows /clock and keeps the edges announced a horizon ahead of simulated time; a
request takes effect at the first step not announced yet. Realtime: it switches on the wall
clock, from the epoch the leader announces on /el/start, with a one-shot timer set for each next
change; a request takes effect at the next step.

Services (std_srvs): ``~/outage_sensing`` and ``~/outage_estimate`` (SetBool: true starts an
outage of G_A or G_B, false ends the one in force), ``~/hold`` (SetBool: true holds the graph in
force, false follows the schedule again) and ``~/switch_to_<j>`` (Trigger: graph j from now on,
held). A refused request answers success = false with the reason. Every update is authenticated
with the run's key (conventions.RUN_KEY_ENV) when the launcher gives one, so that the agents
take the operator's changes and nobody else's.
"""
from __future__ import annotations

import functools
import json
import os
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from el_core.announcer import Announcer, Request, RequestRefused, parse_operator_words, parse_request
from el_core.clock import wall_clock_ns
from el_core.graphs import Segment, TopologyError
from el_core.node_config import TOPOLOGY_PARAMETERS, TopologyConfig
from el_core.params import NS_PER_S
from el_msgs_shim import conventions as cv
from el_msgs_shim import diagnostics as diag
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.checks import MessageChecks
from el_msgs_shim.errors import Unauthenticated
from el_msgs_shim.operator import OPEN_CONTROL_ENV, OPERATOR_REQUEST, TOKEN_PARAMETER, OperatorGate
from el_msgs_shim.params import ThrottledWarning, declare_all
from el_msgs_shim.runtime import Finishable, process_usage, spin_node

HORIZON_WINDOWS = 4   # lockstep: edges announced this many lockstep windows ahead of /clock


def segment_update(seg: Segment, origin: str, key: str | None) -> diag.TopologyUpdate:
    """The update message of a segment, authenticated with ``key`` when there is one."""
    u = diag.TopologyUpdate(seg.from_ns, seg.until_ns, seg.sigma,
                          tuple((e.source, e.target, e.weight) for e in seg.sensing),
                          tuple((e.source, e.target, e.weight) for e in seg.estimate), seg.sensing_outage,
                          seg.estimate_outage, origin)
    return diag.TopologyUpdate(**{**u.__dict__, "auth": diag.topology_auth(u, key)}) if key else u


REFUSED_KEPT = 100   # refused operator requests kept in the report (all are counted)

class _RequestJournal:
    """The requests taken and the horizon announced, one JSON line each, so that a manager
    started again (the launcher's --respawn) announces the same run."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.requests: list[Request] = []
        self.nonces: list[str] = []       # of the sealed requests taken (never taken twice)
        self.promised_ns = 0
        try:
            lines = path.read_text().splitlines()
        except FileNotFoundError:
            lines = []
        for line in lines:
            try:
                doc = json.loads(line)
            except ValueError:
                break   # cut by the death of the process
            if "request" in doc:
                self.requests.append(parse_request(doc["request"]))
            if doc.get("nonce"):
                self.nonces.append(str(doc["nonce"]))
            self.promised_ns = max(self.promised_ns, int(doc.get("promised_ns", 0)))
        self.resumed = bool(lines)

    def write(self, doc: dict) -> None:
        with open(self.path, "a") as fh:
            fh.write(json.dumps(doc) + "\n")


class TopologyNode(MessageChecks, Finishable, Node):
    def __init__(self) -> None:
        super().__init__("topology_manager")
        try:
            cfg = self.cfg = TopologyConfig.from_parameters(declare_all(self, TOPOLOGY_PARAMETERS))
        except (TopologyError, RequestRefused) as exc:
            raise SystemExit(f"error: topology_manager: {exc}") from exc
        self.key = os.environ.get(cv.RUN_KEY_ENV) or None
        self.auth = Authenticator(self.key)
        self.warn = ThrottledWarning(self.get_logger(), time.monotonic_ns)
        self.step_ns = round(cfg.period_s * NS_PER_S)
        self.end_ns = round(cfg.duration_s * NS_PER_S)
        # The realtime epoch of t = 0: from the parameters, or from /el/start.
        self.start_wall_ns = cfg.start_wall_ns
        self.journal = _RequestJournal(Path(cfg.journal_path)) if cfg.journal_path else None
        requests, promised = self._resume(list(cfg.requests))
        horizon = HORIZON_WINDOWS * cfg.window * self.step_ns if cfg.mode == "lockstep" else None
        self.announcer = Announcer(cfg.schedule, self.end_ns, self.step_ns, horizon, requests, promised)
        self.taken: list[dict] = [self._request_doc(r, "replayed") for r in requests]
        self.refused: list[dict] = []   # the first REFUSED_KEPT: a stranger's calls must not fill memory
        self.refused_count = 0
        self.t_seen = 0
        self.pub = self.create_publisher(DiagnosticArray, cv.TOPOLOGY_TOPIC, cv.TOPOLOGY_QOS)
        self.published = {cv.TOPOLOGY_TOPIC: 0}
        self.finished = False
        self.exit_code = 0
        self.switch_timer: Any = None
        self._create_subscriptions()
        self._create_services(len(cfg.schedule.sensing))
        self._create_operator_service()
        self.matched = False
        self.start_timer = self.create_timer(0.01, self.try_start)

    def _resume(self, requests: list[Request]) -> tuple[list[Request], int]:
        """The requests to carry out and the time announced up to [ns]: a manager started again
        takes those of its journal too, and announces the same run."""
        if self.journal is None or not self.journal.resumed:
            return requests, 0
        requests = sorted(set(requests) | set(self.journal.requests), key=lambda r: r.at_ns)
        promised = self.journal.promised_ns
        self.get_logger().info(f"resuming: {len(self.journal.requests)} requests taken before, edges announced "
                               f"up to t = {promised / NS_PER_S:g} s")
        return requests, promised

    def _create_subscriptions(self) -> None:
        if self.cfg.mode == "lockstep":
            # The time is the leader's samples' (tagged with the run's key, as /clock cannot be),
            # taken at /clock's steps. Read from the leader's history: the agents may be waiting
            # for this manager, so no new sample comes, when it was started again, or paused for
            # longer than its lease (the leader's writer then takes it for a new reader).
            self.leader_sub = self.create_subscription(JointState, cv.LEADER_TOPIC, self.on_leader,
                                                       cv.SAMPLE_LATE_READER_QOS, raw=True)
            self._last_leader = time.monotonic()
            self.create_timer(1.0, self.check_leader)
        else:
            self.create_subscription(Header, cv.START_TOPIC, self.on_start, cv.START_QOS, raw=True)

    def _create_services(self, n_graphs: int) -> None:
        """The operator's requests, as ``ros2 service call`` reaches them."""
        for family in ("sensing", "estimate"):
            self.create_service(SetBool, f"~/outage_{family}", functools.partial(self.on_set_bool, "outage", family))
        self.create_service(SetBool, "~/hold", functools.partial(self.on_set_bool, "hold", None))
        for j in range(1, n_graphs + 1):
            self.create_service(Trigger, f"~/switch_to_{j}", functools.partial(self.on_trigger_switch, j))

    def on_set_bool(self, kind: str, family: str | None, req: Any, res: Any) -> Any:
        """``~/outage_<family>`` and ``~/hold`` (std_srvs/SetBool): on = req.data."""
        fields = {"on": req.data} if family is None else {"family": family, "on": req.data}
        return self.on_request(res, kind, **fields)

    def on_trigger_switch(self, graph: int, req: Any, res: Any) -> Any:
        """``~/switch_to_<j>`` (std_srvs/Trigger)."""
        return self.on_request(res, "switch", graph=graph)

    def _create_operator_service(self) -> None:
        """The sealed way in (el_msgs_shim.operator): ``~/operator_request``, a string in (the seal,
        a space, the request's words) and success with a message out, which is the shape of
        diagnostic_msgs/srv/AddDiagnostics; the services above take anonymous calls only under
        open control."""
        self.gate = OperatorGate(self.get_name(), self.key, os.environ.get(OPEN_CONTROL_ENV) == "1",
                                 seen=self.journal.nonces if self.journal else ())
        self.create_service(AddDiagnostics, f"~/{OPERATOR_REQUEST}", self.on_sealed_request)

    def on_sealed_request(self, request, response):
        """A sealed request: carried out as a service call would be."""
        token, _, words = request.load_namespace.strip().partition(" ")
        try:
            nonce = self.gate.admit({OPERATOR_REQUEST: words, TOKEN_PARAMETER: token})
            kind, fields = parse_operator_words(words)
        except Unauthenticated as exc:
            # Throttled: anyone on the domain can call this as often as it likes.
            self.warn("operator", f"refused an operator's request: {exc}")
            response.success, response.message = False, f"refused: {exc}"
            return response
        except RequestRefused as exc:
            response.success, response.message = False, f"refused: {exc}"
            return response
        response.success, response.message = self.carry_out(kind, nonce=nonce, **fields)
        return response

    def _request_doc(self, r: Request, how: str) -> dict:
        return {"t_s": r.at_ns / NS_PER_S, "k": r.at_ns // self.step_ns, "request": r.text(), "what": r.describe(),
                "how": how}

    def try_start(self) -> None:
        if self.pub.get_subscription_count() < self.cfg.expected_subscribers:
            return
        self.start_timer.cancel()
        self.matched = True
        if self.journal is not None and self.journal.resumed and self.cfg.mode == "lockstep":
            # The agents may be as far back as a horizon behind the time seen, and the recorder may
            # not have written what a whole sample history back announced (el_recorder): the new
            # writer gets that again.
            back = max(HORIZON_WINDOWS * self.cfg.window, cv.SAMPLE_QOS.depth) * self.step_ns
            for seg in self.announcer.repeat(max(0, self.t_seen - back)):
                self._publish_segment(seg)
        self.publish_until(self.t_seen)
        if self.cfg.mode == "realtime" and self.start_wall_ns > 0:
            self.switch_on_wall_clock()

    def on_start(self, msg: bytes) -> None:
        epoch = self.checked(cv.START_TOPIC, msg, cv.decode_start_bytes)
        if epoch is None:
            return
        if self.start_wall_ns <= 0:
            self.start_wall_ns = epoch
            if self.matched:
                self.switch_on_wall_clock()

    def now_ns(self) -> int:
        """The latest time this manager knows: /clock in lockstep, the wall clock in realtime."""
        if self.cfg.mode == "realtime":
            return wall_clock_ns() - self.start_wall_ns if self.start_wall_ns > 0 else 0
        return self.t_seen

    def switch_on_wall_clock(self) -> None:
        """Publish what is due now, then sleep (a one-shot timer) until the next change or the end."""
        if self.switch_timer is not None:
            self.destroy_timer(self.switch_timer)
            self.switch_timer = None
        t_ns = self.now_ns()
        self.publish_until(t_ns)
        if self.finished:
            return
        due = self.announcer.next_due_ns(t_ns)
        due = self.end_ns if due is None else due
        self.switch_timer = self.create_timer(max(due - t_ns, 100_000) / 1e9, self.switch_on_wall_clock)

    def publish_until(self, t_ns: int) -> None:
        """Publish what the announcer says is due with time ``t_ns`` seen."""
        if self.stopping:
            return  # asked to finish: an update sent now could leave unacknowledged
        before = self.announcer.promised_ns
        segs = self.announcer.announce(t_ns)
        if self.journal is not None and self.announcer.promised_ns != before:
            # Written before it goes out: a manager started again never announces less.
            self.journal.write({"promised_ns": self.announcer.promised_ns})
        for seg in segs:
            self._publish_segment(seg)
        if t_ns >= self.end_ns:
            self.finish_after_acks([self.pub], recorded=self.cfg.recorded)

    def _publish_segment(self, seg: Segment) -> None:
        origin = "operator" if self.announcer.operated(seg.from_ns) else "schedule"
        self.pub.publish(diag.encode_topology(segment_update(seg, origin, self.key)))
        self.published[cv.TOPOLOGY_TOPIC] += 1

    def check_leader(self) -> None:
        """No leader sample for RESUBSCRIBE_AFTER_S: subscribe again, and the leader's history
        delivers what the old subscription never handed over (as the agents do)."""
        if self.finished or time.monotonic() - self._last_leader < cv.RESUBSCRIBE_AFTER_S:
            return
        self._last_leader = time.monotonic()
        self.destroy_subscription(self.leader_sub)
        self.leader_sub = self.create_subscription(JointState, cv.LEADER_TOPIC, self.on_leader,
                                                   cv.SAMPLE_LATE_READER_QOS, raw=True)

    def on_leader(self, msg: bytes) -> None:
        self._last_leader = time.monotonic()
        try:
            t = cv.decode_joint_header(msg, 0)
            # The steps /clock is published at: the announcements follow time exactly as they
            # did on it. Only those are authenticated: the others are not used.
            if (t // self.step_ns) % cv.CLOCK_EVERY_STEPS and t != self.end_ns:
                return
            self.auth.check(cv.LEADER_TOPIC, msg)
        except cv.MessageError as exc:
            self.refuse(cv.LEADER_TOPIC, exc)
            return
        if t > self.t_seen:
            self.t_seen = t
        if self.matched:
            self.publish_until(self.t_seen)

    def on_request(self, response, kind: str, **fields):
        """An anonymous service call: taken only under open control (el_msgs_shim.operator)."""
        try:
            self.gate.admit({OPERATOR_REQUEST: kind})
        except Unauthenticated as exc:
            self.warn("operator", f"refused a call of its {kind} service: {exc}")
            response.success, response.message = False, f"refused: {exc}"
            return response
        response.success, response.message = self.carry_out(kind, **fields)
        return response

    def carry_out(self, kind: str, family: str | None = None, on: bool | None = None,
                  graph: int | None = None, nonce: str = "") -> tuple[bool, str]:
        """An operator's request, from the step the announcer gives: (True, what and when), or
        (False, why it was refused)."""
        what = kind + (f" {family}" if family else "") + (f" {'on' if on else 'off'}" if on is not None else "") + \
            (f" {graph}" if graph is not None else "")
        try:
            if not self.key:
                raise RequestRefused(f"this manager has no run key ({cv.RUN_KEY_ENV}): the agents could not tell "
                                     f"its changes from a stranger's (start it with the launcher)")
            if not self.matched or self.stopping:
                raise RequestRefused("the run has not started yet" if not self.matched else "the run is over")
            r = self.announcer.request(kind, self.now_ns(), family=family, on=on, graph=graph)
        except RequestRefused as exc:
            self.refused_count += 1
            if len(self.refused) < REFUSED_KEPT:
                self.refused.append({"request": what, "reason": str(exc), "t_s": self.now_ns() / NS_PER_S})
            self.get_logger().warning(f"refused {what}: {exc}")
            return False, f"refused: {exc}"
        if self.journal is not None:
            self.journal.write({"request": r.text(), **({"nonce": nonce} if nonce else {})})
        doc = self._request_doc(r, "service")
        self.taken.append(doc)
        text = f"{r.describe()} at t = {r.at_ns / NS_PER_S:g} s (step {doc['k']})"
        self.get_logger().info(text)
        if self.cfg.mode == "realtime":
            self.switch_on_wall_clock()
        else:
            self.publish_until(self.t_seen)
        return True, text

    def stop_publishers(self) -> list:
        return [self.pub]

    def report(self) -> dict:
        return {"node": "topology_manager", "published": self.published, "requests": self.taken,
                "refused_requests": self.refused, "refused_count": self.refused_count,
                "unauthenticated": self.unauthenticated, "usage": process_usage()}

    def on_shutdown(self) -> None:
        self.write_report(self.report(), self.cfg.report_path)


def main(args=None) -> None:
    raise SystemExit(spin_node(TopologyNode, args))


if __name__ == "__main__":
    main()
