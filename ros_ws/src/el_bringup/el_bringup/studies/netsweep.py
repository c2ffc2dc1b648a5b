"""The network sweep: a grid of realtime runs, every agent on its own host, each link delayed and
lossy, against the single-host run as baseline.

``netsweep(scenario, delays_ms, losses_percent, out)`` runs the baseline and then each (delay,
loss) of the grid through :func:`el_bringup.launcher.run`, and writes DIR/netsweep.csv,
DIR/netsweep.json and DIR/netsweep.png (tail RMS tracking error, the outage ball, the slowest
observer re-convergence, and the claims that hold, against delay for each loss).
"""
from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from operator import itemgetter
from pathlib import Path
from typing import Any

from el_analysis.report import draw_netsweep
from el_bringup.launcher import LaunchError, RunOptions, run
from el_bringup.nodes import node_names
from el_bringup.progress import Progress
from el_bringup.studies.results import StudyFiles
from el_core.delay import LinkDelay
from el_experiment.deployment import parse_deployment
from el_experiment.scenario import Scenario

COLUMNS = ("delay_ms", "loss_percent", "compensated", "tail_rms_err_q", "outage_max_err_q", "observer_reconvergence_s",
           "claims_held", "claims_checked", "missing_data_steps", "real_time_factor", "rate_held", "error")


def sweep_deployment(sc: Scenario, delay_ms: float, loss_percent: float, jitter_ms: float = 0.0):
    """Every agent on its own host, every agent's link delayed and lossy; the leader, topology
    manager and recorder on an unimpaired host."""
    nodes, agents = node_names(sc, record=True)
    link = {"delay_ms": delay_ms, "jitter_ms": jitter_ms, "loss_percent": loss_percent}
    data = {"name": f"sweep_d{delay_ms:g}_l{loss_percent:g}",
            "hosts": {"control": {"nodes": [n for n in nodes if n not in agents]}},
            "agent_hosts": {"count": "each", "link": link}}
    return parse_deployment(data, "netsweep", nodes, agents, sc.duration_s)


def _row(delay, loss, result=None, error=None, compensated: bool = False) -> dict:
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(delay_ms=delay, loss_percent=loss, error=error, compensated=compensated)
    doc = result.metrics if result is not None else None
    if doc:
        s = doc["summary"]
        reconv = [x for x in s.get("observer_reconvergence_s", []) if x is not None]
        claimed = [c for c in doc["claims"] if c.get("claimed", True) and c["pass"] is not None]
        reps = doc.get("realtime") or {}
        row.update(tail_rms_err_q=s.get("err_q_tail_rms"), outage_max_err_q=s.get("err_q_outage_max"),
                   observer_reconvergence_s=max(reconv) if reconv else None,
                   claims_held=sum(1 for c in claimed if c["pass"]), claims_checked=len(claimed),
                   missing_data_steps=sum(r.get("realtime", {}).get("missing_data_steps", 0) for r in reps.values()),
                   real_time_factor=doc.get("real_time_factor"), rate_held=doc.get("realtime_rate_held"))
    return row


def netsweep(sc: Scenario, delays_ms: Sequence[float], losses_percent: Sequence[float], out: Path,
             say: Callable[[str], None] = print, compensations: Sequence[bool] = (False,)) -> list[dict]:
    """Run the baseline and the grid, each cell once per entry of ``compensations`` (the delay
    compensation of el_core.delay off or on); write the table and the figure; return the rows
    (baseline first, with delay and loss None)."""
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    cells = len(delays_ms) * len(losses_percent) * len(compensations)
    say(f"netsweep {sc.name}: {cells} realtime runs of {sc.duration_s:g} s, every agent on its own host, plus the "
        f"single-host baseline -> {out}")
    bar = Progress(f"netsweep {sc.name}", 1 + cells, "runs", enabled=say is print, stream=sys.stdout)
    say = bar.write if say is print else say
    try:
        base = run(sc, out / "baseline", RunOptions(mode="realtime", quiet=True))
        rows.append(_row(None, None, base))
    except LaunchError as exc:
        rows.append(_row(None, None, error=str(exc).splitlines()[0]))
    say(f"  baseline (one host): tail RMS {_show(rows[-1]['tail_rms_err_q'])} rad")
    bar.advance()
    for delay in delays_ms:
        for loss in losses_percent:
            for comp in compensations:
                cell_sc = replace(sc, delay=LinkDelay(0, comp))
                try:
                    res = run(cell_sc, out / (f"d{delay:g}_l{loss:g}" + ("_comp" if comp else "")),
                              RunOptions(mode="realtime", quiet=True, deployment=sweep_deployment(sc, delay, loss)))
                    rows.append(_row(delay, loss, res, compensated=comp))
                except LaunchError as exc:
                    rows.append(_row(delay, loss, error=str(exc).splitlines()[0], compensated=comp))
                r = rows[-1]
                say(f"  delay {delay:g} ms, loss {loss:g} %{', compensated' if comp else ''}: tail RMS "
                    f"{_show(r['tail_rms_err_q'])} rad, outage ball {_show(r['outage_max_err_q'])} rad, claims "
                    f"{r['claims_held']}/{r['claims_checked']}" + (f", error: {r['error']}" if r["error"] else ""))
                bar.advance()
    bar.close(complete=True)
    doc = {"scenario": sc.name, "duration_s": sc.duration_s, "communication_period_s": sc.period_s, "rows": rows}
    StudyFiles(out, "netsweep").write([(c, itemgetter(c)) for c in COLUMNS], rows, doc,
                                      lambda path: draw_netsweep(rows, path, sc.name))
    return rows


def _show(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"
