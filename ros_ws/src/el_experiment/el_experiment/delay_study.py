"""How much delay the network takes: ``scripts/el study delay``.

The paper assumes neighbour data are current. This study delays every received sample by a
whole number of communication periods (el_core.delay, exact and deterministic: the reference
run, which a lockstep run equals) for communication periods of 1 ms and 5 ms, with and without
the delay compensation, and finds the largest one-way delay at which claims 1 (almost tracked by
t = 10 s) and 2 (a bounded ball while G_B is empty) still hold, at it and at every smaller one.
"""
from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from el_core.delay import LinkDelay
from el_core.params import NS_PER_S
from el_experiment.metrics import claims, summary
from el_experiment.reference import run_reference
from el_experiment.scenario import Scenario

PERIODS_S = (0.001, 0.005)
DELAYS_MS = (0, 1, 2, 3, 5, 7, 10, 15, 20, 30, 40)


class DelayStudyError(ValueError):
    """A period the scenario's physics step does not divide."""


@dataclass(frozen=True)
class DelayRow:
    """One reference run: communication period [s], delay [steps] and [s], compensated or not,
    what it measured [rad] and which claims held (claim id -> holds, None: not covered)."""

    period_s: float
    delay_steps: int
    delay_s: float
    compensate: bool
    tail_err_q: float
    outage_ball: float
    claims: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def holds_1_and_2(self) -> bool:
        return bool(self.claims.get(1)) and bool(self.claims.get(2))


def with_period(sc: Scenario, period_s: float) -> Scenario:
    """The scenario sampled every ``period_s`` [s], its physics step kept."""
    period_ns = round(period_s * NS_PER_S)
    physics_ns = sc.period_ns // sc.substeps
    if period_ns % physics_ns or sc.duration_ns % period_ns or sc.defined_duration_ns % period_ns:
        raise DelayStudyError(f"{sc.name}: a period of {period_s * 1e3:g} ms is not a whole number of its physics "
                              f"steps ({physics_ns / 1e6:g} ms) or does not divide its duration")
    return replace(sc, period_ns=period_ns, substeps=period_ns // physics_ns)


def _row(job: tuple[Scenario, int, bool]) -> DelayRow:
    sc, steps, compensate = job
    run_sc = replace(sc, delay=LinkDelay(steps, compensate))
    t0 = time.perf_counter()
    try:
        traj = run_reference(run_sc)
    except (ValueError, OverflowError, FloatingPointError):
        # The state left the reals: the delayed loop is unstable, every claim fails.
        return DelayRow(sc.period_s, steps, steps * sc.period_s, compensate, math.inf, math.inf,
                        {1: False, 2: False, 3: False}, time.perf_counter() - t0)
    wall = time.perf_counter() - t0
    s = summary(traj, run_sc)
    verdict = {c["id"]: c["pass"] for c in claims(traj, run_sc, s=s)}
    return DelayRow(sc.period_s, steps, steps * sc.period_s, compensate, s["err_q_tail_max"], s["err_q_outage_max"],
                    verdict, wall)


def largest_delay(rows: Sequence[DelayRow], period_s: float, compensate: bool) -> float:
    """The largest delay [s] at which claims 1 and 2 hold, at it and at every smaller delay of
    the study (NaN: not even without delay)."""
    best = math.nan
    for r in sorted((r for r in rows if r.period_s == period_s and (r.compensate == compensate or not r.delay_steps)),
                    key=lambda r: r.delay_steps):
        if not r.holds_1_and_2:
            break
        best = r.delay_s
    return best


def delay_study(sc: Scenario, periods_s: Sequence[float] = PERIODS_S, delays_ms: Sequence[float] = DELAYS_MS,
                processes: int = 2, progress: Callable[[DelayRow, int], None] | None = None) -> list[DelayRow]:
    """Every (period, delay, compensation) of the grid; delays are rounded to whole periods."""
    jobs = []
    for period in periods_s:
        psc = with_period(sc, period)
        for steps in sorted({round(d / 1e3 / period) for d in delays_ms}):
            for compensate in (False, True):
                if steps or not compensate:   # nothing to compensate without delay
                    jobs.append((psc, steps, compensate))
    rows = []
    with multiprocessing.get_context("fork").Pool(processes) as pool:
        for row in pool.imap_unordered(_row, jobs):
            rows.append(row)
            if progress is not None:
                progress(row, len(jobs))
    return sorted(rows, key=lambda r: (r.period_s, r.compensate, r.delay_steps))
