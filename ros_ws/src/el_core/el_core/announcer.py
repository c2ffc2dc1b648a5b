"""What the topology manager announces, and when: the scenario's schedule changed by an
operator's requests (start or end an outage of G_A or G_B, hold the current graph, switch to
graph j). Free of ROS: the node hands it the time and the requests.

Lockstep. The manager announces the edges only a horizon ahead of the simulated time it has
seen on /clock (:attr:`Announcer.promised_ns`: everything before it is announced and can no
longer change), extending the announcement as time goes. A request takes effect at the first
step not announced yet, so whatever the wall-clock timing, the run is the one the schedule and
the requests' effect times define (el_experiment.reference.run_reference replays it).

Realtime. A segment is announced when its time comes; a request takes effect at the next step.
"""
from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, replace

from el_core.graphs import EMPTY, Segment, TopologySchedule
from el_core.params import NS_PER_S

FAMILIES = {"sensing": "G_A", "estimate": "G_B"}


class RequestRefused(ValueError):
    """A request the manager does not carry out; the message says why."""


@dataclass(frozen=True)
class Request:
    """An operator's change from ``at_ns`` on: ``outage`` of ``family`` on/off, ``hold`` on/off,
    or ``switch`` to graph ``graph`` (1-based; it then holds until ``hold`` off)."""

    at_ns: int
    kind: str
    family: str | None = None
    on: bool | None = None
    graph: int | None = None

    def text(self) -> str:
        """'t_s kind args': the form of the manager's ``requests`` parameter (a replay)."""
        t = f"{self.at_ns / NS_PER_S!r}"
        if self.kind == "outage":
            return f"{t} outage {self.family} {'on' if self.on else 'off'}"
        if self.kind == "hold":
            return f"{t} hold {'on' if self.on else 'off'}"
        return f"{t} switch {self.graph}"

    def describe(self) -> str:
        if self.kind == "outage" and self.family is not None:
            return f"{FAMILIES[self.family]} outage {'starts' if self.on else 'ends'}"
        if self.kind == "hold":
            return "graph held" if self.on else "schedule followed again"
        return f"switch to graph {self.graph} (held)"


def parse_request(text: str) -> Request:
    """The inverse of :meth:`Request.text`; raises :class:`RequestRefused` naming what is wrong."""
    parts = text.split()
    try:
        at_ns = round(float(parts[0]) * NS_PER_S)
        kind = parts[1]
        if kind == "outage" and len(parts) == 4 and parts[2] in FAMILIES and parts[3] in ("on", "off"):
            return Request(at_ns, kind, family=parts[2], on=parts[3] == "on")
        if kind == "hold" and len(parts) == 3 and parts[2] in ("on", "off"):
            return Request(at_ns, kind, on=parts[2] == "on")
        if kind == "switch" and len(parts) == 3:
            return Request(at_ns, kind, graph=int(parts[2]))
    except (IndexError, ValueError):
        pass
    raise RequestRefused(f"request {text!r} is not 't_s outage sensing|estimate on|off', 't_s hold on|off' or "
                         f"'t_s switch J'")


OPERATOR_WORDS = "'outage sensing|estimate on|off', 'hold on|off' or 'switch J'"


def parse_operator_words(text: str) -> tuple[str, dict]:
    """An operator's request as typed (``hold on``): its kind and the fields of
    :meth:`Announcer.request`; raises :class:`RequestRefused` naming what is wrong."""
    try:
        r = parse_request(f"0 {text}")
    except RequestRefused:
        raise RequestRefused(f"request {text!r} is not {OPERATOR_WORDS}") from None
    fields = {"family": r.family, "on": r.on, "graph": r.graph}
    return r.kind, {k: v for k, v in fields.items() if v is not None}


@dataclass(frozen=True)
class _State:
    hold: int | None = None                   # graph index held, None: the schedule's sigma
    forced: tuple = ((None, -1), (None, -1))     # per family (sensing, estimate): (True|False|None, until_ns)


def _family_index(family: str) -> int:
    return 0 if family == "sensing" else 1


class OperatedSchedule:
    """The schedule as changed by ``requests`` (sorted by time, applied in order)."""

    def __init__(self, schedule: TopologySchedule, requests: Sequence[Request] = ()) -> None:
        self.schedule = schedule
        self.requests: list[Request] = sorted(requests, key=lambda r: r.at_ns)
        # segments() of one end, computed once: the manager asks for them every half horizon,
        # and a long run (a soak) has thousands (measured: recomputed, they cost the manager
        # 0.75 CPU s per simulated s of a 1145 s run, against 0.07 for 40 s).
        self._segments: dict[int, tuple[list[Segment], list[int]]] = {}

    def _state(self, t_ns: int) -> _State:
        st = _State()
        for r in self.requests:
            if r.at_ns > t_ns:
                break
            st = self._apply(st, r)
        return st

    def _apply(self, st: _State, r: Request) -> _State:
        if r.kind == "hold":
            return replace(st, hold=self.schedule.sigma(r.at_ns) if st.hold is None else st.hold) if r.on \
                else replace(st, hold=None)
        if r.kind == "switch":
            return replace(st, hold=r.graph)
        forced = list(st.forced)
        assert r.family is not None  # every outage request names its family (parse_request, request)
        i = _family_index(r.family)
        if r.on:
            forced[i] = (True, -1)
        else:
            # Ends the outage in force: an operator's, or the scheduled window (until its end;
            # a later scheduled outage still comes).
            end = next((o.end_ns for o in self.schedule.outages if o.family == r.family and o.covers(r.at_ns)), -1)
            forced[i] = (False, end) if end >= 0 else (None, -1)
        return replace(st, forced=tuple(forced))

    def _outage(self, st: _State, family: str, t_ns: int) -> bool:
        value, until = st.forced[_family_index(family)]
        if value is True:
            return True
        if value is False and (until < 0 or t_ns < until):
            return False
        return self.schedule.in_outage(family, t_ns)

    def sigma(self, t_ns: int) -> int:
        st = self._state(t_ns)
        return st.hold if st.hold is not None else self.schedule.sigma(t_ns)

    def in_outage(self, family: str, t_ns: int) -> bool:
        return self._outage(self._state(t_ns), family, t_ns)

    def sensing_edges(self, t_ns: int):
        return EMPTY if self.in_outage("sensing", t_ns) else self.schedule.sensing[self.sigma(t_ns) - 1].edges

    def estimate_edges(self, t_ns: int):
        return EMPTY if self.in_outage("estimate", t_ns) else self.schedule.estimate[self.sigma(t_ns) - 1].edges

    def operated(self, t_ns: int) -> bool:
        """Whether a request shapes the edges at t (for the record: 'operator' vs 'schedule')."""
        st = self._state(t_ns)
        return st.hold is not None or any(v is True or (v is False and (u < 0 or t_ns < u)) for v, u in st.forced)

    def segments(self, end_ns: int) -> list[Segment]:
        return self._indexed(end_ns)[0]

    def segments_from(self, end_ns: int, t_ns: int) -> list[Segment]:
        """The segments of :meth:`segments` that hold at or after ``t_ns``."""
        segs, starts = self._indexed(end_ns)
        return segs[max(bisect.bisect_right(starts, t_ns) - 1, 0):]

    def _indexed(self, end_ns: int) -> tuple[list[Segment], list[int]]:
        cached = self._segments.get(end_ns)
        if cached is None:
            segs = self._compute_segments(end_ns)
            cached = self._segments[end_ns] = (segs, [s.from_ns for s in segs])
        return cached

    def _compute_segments(self, end_ns: int) -> list[Segment]:
        times = set(self.schedule.change_times(end_ns))
        for r in self.requests:
            if 0 <= r.at_ns <= end_ns:
                times.add(r.at_ns)
            if r.kind == "outage" and not r.on:
                end = next((o.end_ns for o in self.schedule.outages if o.family == r.family and o.covers(r.at_ns)), -1)
                if 0 <= end <= end_ns:
                    times.add(end)
        ordered = sorted(times)
        return [Segment(a, b, self.sigma(a), self.sensing_edges(a), self.estimate_edges(a),
                        self.in_outage("sensing", a), self.in_outage("estimate", a))
                for a, b in zip(ordered, [*ordered[1:], -1])]

    def check(self, r: Request, end_ns: int) -> None:
        """Refuse a request that cannot be carried out at its time (raises :class:`RequestRefused`)."""
        if r.at_ns >= end_ns:
            raise RequestRefused(f"the run ends at t = {end_ns / NS_PER_S:g} s: no step is left for it")
        st = self._state(r.at_ns)
        if r.kind == "outage":
            assert r.family is not None  # every outage request names its family (parse_request, request)
            name = FAMILIES[r.family]
            now = self._outage(st, r.family, r.at_ns)
            if r.on and now:
                raise RequestRefused(f"{name} is in an outage already at t = {r.at_ns / NS_PER_S:g} s")
            if not r.on and not now:
                raise RequestRefused(f"no outage of {name} is in force at t = {r.at_ns / NS_PER_S:g} s")
        elif r.kind == "hold":
            if r.on and st.hold is not None:
                raise RequestRefused(f"graph {st.hold} is held already")
            if not r.on and st.hold is None:
                raise RequestRefused("no graph is held: the schedule is followed already")
        elif r.kind == "switch":
            m = len(self.schedule.sensing)
            if not 1 <= (r.graph or 0) <= m:
                raise RequestRefused(f"graph {r.graph} does not exist: the scenario has graphs 1..{m}")
            if r.graph is None or not self.schedule.sensing[r.graph - 1].has_leader_spanning_tree():
                raise RequestRefused(f"G_A,{r.graph} has no directed spanning tree rooted at the leader")
        else:
            raise RequestRefused(f"unknown request {r.kind!r}")


class Announcer:
    """The segments to publish as time goes, and the time a request takes effect.

    Parameters
    ----------
    schedule
        The scenario's schedule.
    end_ns
        The run's end [ns].
    step_ns
        The sample period h [ns]; requests take effect on the step grid.
    horizon_ns
        Lockstep: how far ahead of the time seen the edges are announced (a multiple of
        ``step_ns``); None: realtime (each segment when it begins).
    requests
        Requests to replay (their effect times as recorded by an earlier run).
    promised_ns
        Lockstep: what an earlier manager of this run had announced already (a restart).
    """

    def __init__(self, schedule: TopologySchedule, end_ns: int, step_ns: int, horizon_ns: int | None,
                 requests: Sequence[Request] = (), promised_ns: int = 0) -> None:
        self.plan = OperatedSchedule(schedule, requests)
        self.end_ns, self.step_ns, self.horizon_ns = end_ns, step_ns, horizon_ns
        self.promised_ns = promised_ns
        self._sent: set = set()   # realtime: (from_ns, until_ns, sigma) published

    @property
    def requests(self) -> list[Request]:
        return list(self.plan.requests)

    def effect_time(self, t_ns: int) -> int:
        """When a request made with time ``t_ns`` seen takes effect."""
        if self.horizon_ns is not None:
            return self.promised_ns
        return (max(t_ns, 0) // self.step_ns + 1) * self.step_ns

    def request(self, kind: str, t_ns: int, family: str | None = None, on: bool | None = None,
                graph: int | None = None) -> Request:
        """Take a request made at time ``t_ns`` (the latest seen); returns it with its effect time."""
        r = Request(self.effect_time(t_ns), kind, family, on, graph)
        self.plan.check(r, self.end_ns)
        self.plan = OperatedSchedule(self.plan.schedule, [*self.plan.requests, r])
        return r

    def announce(self, t_ns: int) -> list[Segment]:
        """The segments (their ``until_ns`` as far as announced) to publish now, time ``t_ns`` seen."""
        if self.horizon_ns is None:
            out = []
            for seg in self.plan.segments(self.end_ns):
                key = (seg.from_ns, seg.until_ns, seg.sigma, seg.sensing, seg.estimate)
                if seg.from_ns <= t_ns and key not in self._sent:
                    self._sent.add(key)
                    out.append(seg)
            return out
        # Extend by the horizon once half of it is used up: one update per half horizon.
        if self.promised_ns >= self.end_ns or (self.promised_ns > 0 and t_ns + self.horizon_ns // 2 < self.promised_ns):
            return []
        new = min(t_ns + self.horizon_ns, self.end_ns)
        if new <= self.promised_ns:
            return []
        out = []
        for seg in self.plan.segments_from(self.end_ns, self.promised_ns):
            natural = seg.until_ns if seg.until_ns >= 0 else None
            if natural is not None and natural <= self.promised_ns:
                continue
            if seg.from_ns >= new:
                break
            if natural is not None and natural <= new:
                until = natural
            elif new >= self.end_ns:
                until = -1 if natural is None else natural
            else:
                until = new
            out.append(replace(seg, until_ns=until))
        self.promised_ns = new
        return out

    def repeat(self, from_ns: int) -> list[Segment]:
        """Lockstep: what was announced of [from_ns, promised) once more, as it was announced (a
        manager started again sends it: the last announcement may have died in the old writer's
        queue before every agent had it, and an agent would then wait for it for ever)."""
        if self.horizon_ns is None or self.promised_ns <= 0:
            return []
        out = []
        for seg in self.plan.segments_from(self.end_ns, from_ns):
            if seg.from_ns >= self.promised_ns:
                break
            natural = seg.until_ns if seg.until_ns >= 0 else None
            if self.promised_ns >= self.end_ns:
                until = -1 if natural is None else natural
            else:
                until = natural if natural is not None and natural <= self.promised_ns else self.promised_ns
            out.append(replace(seg, until_ns=until))
        return out

    def next_due_ns(self, t_ns: int) -> int | None:
        """Realtime: the next time something is to be announced, None if nothing is left."""
        later = [s.from_ns for s in self.plan.segments_from(self.end_ns, t_ns) if s.from_ns > t_ns]
        return min(later) if later else None

    def operated(self, t_ns: int) -> bool:
        return self.plan.operated(t_ns)
