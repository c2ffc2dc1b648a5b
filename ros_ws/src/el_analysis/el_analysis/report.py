"""``scripts/el analyze RUN_DIR [OTHER]``: metrics, figures and a report from a run's bag.

Writes RUN_DIR/report/: metrics.json (the format of docs/analysis.md, 'metrics.json' plus ``per_agent``,
``messages``, ``problems``), one PNG per figure, report.md and a self-contained report.html.
"""
from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from el_analysis.recording import AnalysisError, Recording, read_recording, recorded_scenario_name, topology_segments
from el_core.node_config import law_values_of
from el_experiment.metrics import (
    CLAIM3_WINDOW_S,
    dumps,
    metrics,
    observer_converged_since,
    observer_tolerances,
    outage_window,
    summary,
)
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario

SETTLE_THRESHOLD_RAD = 0.05      # an agent has "reached" the leader when ||q_i - q0|| stays below this


def _stays_below(t, err, threshold, until=None) -> float:
    """First time after which err < threshold up to ``until`` (inf if never)."""
    mask = t < until if until is not None else np.ones_like(t, bool)
    t, err = t[mask], err[mask]
    above = np.nonzero(~(err < threshold))[0]
    if above.size == 0:
        return float(t[0]) if t.size else math.inf
    return float(t[above[-1] + 1]) if above[-1] + 1 < t.size else math.inf


def per_agent(rec: Recording) -> dict:
    """Settling, outage, tail, observer, effort and chattering measures of every agent."""
    sc, tr = rec.scenario, rec.traj
    valid = tr.t < sc.duration_s - 1e-9
    t = tr.t[valid]
    outage = outage_window(sc)
    tol_r, tol_v = observer_tolerances(sc)
    out = {}
    for c, a in enumerate(sc.agents):
        e_q = np.linalg.norm(tr.q[valid, c] - tr.q0[valid], axis=1)
        e_r = np.linalg.norm(tr.r_hat[valid, c] - tr.q0[valid], axis=1)
        e_v = np.linalg.norm(tr.v_hat[valid, c] - tr.dq0[valid], axis=1)
        tail = t >= sc.duration_s - CLAIM3_WINDOW_S
        tau = tr.effort[valid, c]
        # effort k is the torque applied over [t_{k-1}, t_k): sample 0 carries none
        tau = tau[1:] if tau.shape[0] > 1 else tau
        signs = np.sign(tau)
        changes = np.sum((signs[1:] * signs[:-1]) < 0, axis=0)
        span = max(t[-1] - t[0], 1e-12) if t.size else 1.0
        doc = {
            "settle_time_s": _stays_below(t, e_q, SETTLE_THRESHOLD_RAD, outage[0] if outage else None),
            "outage_max_err_q": (float(np.nanmax(e_q[(t >= outage[0]) & (t < outage[1])]))
                                 if outage and ((t >= outage[0]) & (t < outage[1])).any() else None),
            "tail_rms_err_q": float(np.sqrt(np.nanmean(e_q[tail] ** 2))) if tail.any() else None,
            "observer_tol_r": float(tol_r[c]), "observer_tol_v": float(tol_v[c]),
            "observer_convergence_s": observer_converged_since(t, e_r, e_v, tol_r[c], tol_v[c],
                                                               until=outage[0] if outage else None),
            "observer_reconvergence_s": (observer_converged_since(t, e_r, e_v, tol_r[c], tol_v[c], start=outage[1])
                                         - outage[1]) if outage and t.size and t[-1] >= outage[1] else None,
            "rms_torque": [float(x) for x in np.sqrt(np.nanmean(tau ** 2, axis=0))],
            "chattering_per_s": [float(x) for x in changes / span],
        }
        out[f"agent_{a.agent_id}"] = doc
    return out


def _baseline(rec: Recording) -> Recording | None:
    """The recording of the mu = 1.5 run in the same parent directory, for claims 4 and 5."""
    sc = rec.scenario
    if sc.baseline is None:
        return None
    try:
        base_name = load_scenario(Path(sc.source).parent / sc.baseline).name
    except Exception:  # the name is then the file's stem
        base_name = Path(sc.baseline).stem
    for sibling in sorted(rec.run_dir.parent.iterdir()):
        # Only the sibling whose bag names the baseline scenario is read in full.
        if sibling == rec.run_dir or recorded_scenario_name(sibling) != base_name:
            continue
        try:
            other = read_recording(sibling)
        except AnalysisError:
            continue
        if abs(other.scenario.duration_s - sc.duration_s) < 1e-9:
            return other
    return None


def published_by_nodes(run_dir: Path) -> dict[str, int]:
    """Messages per topic the nodes say they published (DIR/reports/*.json, the recorder's own
    aside); a report that cannot be read counts nothing."""
    published: dict[str, int] = {}
    for path in sorted(RunDir(run_dir).reports.glob("*.json")):
        if path.stem == "recorder":
            continue
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        for topic, n in doc.get("published", {}).items():
            if isinstance(n, int):
                published[topic] = published.get(topic, 0) + n
    return published


def published_not_recorded(run_dir: Path, counts: dict) -> list[str]:
    """Where the nodes' own reports say they published more than the bag holds: after a SIGKILL
    of the launcher nobody else compared them."""
    return [f"{topic}: the nodes published {n} messages, the bag holds {counts.get(topic, 0)}"
            for topic, n in sorted(published_by_nodes(run_dir).items()) if counts.get(topic, 0) < n]


ANALYSIS_STAGES = ("bag read", "baseline read", "metrics", "figures and report")


def analyse(run_dir: Path, expect_scenario: str | None = None, figures: bool = True,
            progress: Callable[[str], None] | None = None) -> dict:
    """Read the bag of ``run_dir``, write ``run_dir/report/`` and return the metrics document;
    ``progress(stage)`` after each of ANALYSIS_STAGES."""
    done = progress or (lambda stage: None)
    rec = read_recording(Path(run_dir), expect_scenario)
    done(ANALYSIS_STAGES[0])
    base_rec = _baseline(rec)
    done(ANALYSIS_STAGES[1])
    base = (dict(summary(base_rec.traj, base_rec.scenario), mu=base_rec.scenario.controller.mu)
            if base_rec else None)
    doc = metrics(rec.traj, rec.scenario, rec.mode, base)
    doc["per_agent"] = per_agent(rec)
    doc["messages"] = dict(sorted(rec.counts.items()))
    doc["problems"] = rec.problems + published_not_recorded(run_dir, rec.counts)
    doc["truncated"] = rec.truncated
    doc["events"] = rec.events
    doc["gain_changes"] = rec.gain_changes
    doc["operator_topology"] = [dict(from_s=u.from_s, until_s=u.until_s, sigma=u.sigma, sensing_outage=u.sensing_outage,
                                     estimate_outage=u.estimate_outage)
                                for u in topology_segments(rec.topology) if u.origin == "operator"]
    doc["network"] = rec.network
    doc["baseline_run"] = str(base_rec.run_dir) if base_rec else None
    doc["wall_time_s"] = rec.wall_s
    doc["real_time_factor"] = rec.real_time_factor
    doc["settle_threshold_rad"] = SETTLE_THRESHOLD_RAD
    doc["observer_tolerance"] = ("2 (d a0 + omega2) h for v_hat, 2 (d v0 + omega1) h for r_hat "
                                 "(docs/analysis.md, 'Analysis')")
    out = RunDir(run_dir).analysis
    out.mkdir(parents=True, exist_ok=True)
    RunDir(out).metrics.write_text(dumps(doc))
    done(ANALYSIS_STAGES[2])
    if figures:
        # matplotlib costs about a second to import: only a run that draws pays for it.
        from el_analysis.figures import draw_all
        figs = draw_all(rec, out, baseline=base_rec)
        write_report(rec, doc, figs, out)
    done(ANALYSIS_STAGES[3])
    return doc


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return "inf" if math.isinf(x) else f"{x:.4g}"
    if isinstance(x, list):
        return ", ".join(_fmt(v) for v in x)
    return str(x)


def _markdown(rec: Recording, doc: dict, figs: list) -> str:
    """The report as Markdown: one section after the other, each only where the run has its data."""
    lines = _scenario_section(rec, doc) + _claims_section(rec, doc)
    lines += ["", "## Figures", ""]
    for name, title in figs:
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    lines += _agents_section(doc)
    if any(a.get("effort_limit") or a.get("velocity_exceeded") for a in doc.get("actuation", {}).values()):
        lines += _actuation_section(doc["actuation"], rec.scenario)
    if rec.events:
        lines += _events_section(rec.events)
    if rec.network:
        lines += network_section(rec.network)
    if rec.gain_changes:
        lines += _gains_section(rec.gain_changes)
    if doc.get("operator_topology"):
        lines += _operator_section(doc["operator_topology"], rec.scenario.duration_s)
    lines += ["", "## Messages per topic", "", "| topic | messages |", "|---|---|"]
    lines += [f"| `{t}` | {n} |" for t, n in doc["messages"].items()]
    lines += ["", "## Problems found in the recording", ""]
    lines += [f"- {p}" for p in doc["problems"]] or ["none: no gap, no duplicate, the file is complete."]
    return "\n".join(lines) + "\n"


def _scenario_section(rec: Recording, doc: dict) -> list[str]:
    sc = rec.scenario
    lines = [f"# Run report: {sc.name} ({rec.mode})", "",
             f"Run directory `{rec.run_dir}`; read from its bag only.", "",
             "## Scenario", "",
             f"{len(sc.agents)} followers, {sc.duration_s:g} s, communication period h = {sc.period_s * 1e3:g} ms, "
             f"{sc.substeps} physics steps per period; controller mu = {sc.controller.mu:g}, eta = "
             f"{sc.controller.eta:g}, beta = {sc.controller.beta:g}"
             + (f", continuous law epsilon = {sc.controller.epsilon:g}" if sc.controller.epsilon else ", sign law")
             + f"; observer omega1 = {sc.observer.omega1:g}, omega2 = {sc.observer.omega2:g}.", ""]
    ow = outage_window(sc)
    if ow:
        lines += [f"G_B outage: [{ow[0]:g}, {ow[1]:g}) s.", ""]
    rtf = doc.get("real_time_factor")
    lines += [f"Real-time factor (simulated s per wall s, from the bag's receive times): {_fmt(rtf)}.", ""]
    return lines


def _claims_section(rec: Recording, doc: dict) -> list[str]:
    sc = rec.scenario
    lines = ["## The paper's claims", "", "| claim | measured | threshold | margin | result |", "|---|---|---|---|---|"]
    for c in doc["claims"]:
        res = {True: "pass", False: "FAIL", None: "not covered by this run"}[c["pass"]]
        if not c.get("claimed", True) and c["pass"] is not None:
            res = f"not claimed for this scenario ({'holds' if c['pass'] else 'does not hold'})"
        lines.append(f"| {c['id']}. {c['text']} | {_fmt(c['measured'])} | {_fmt(c.get('threshold'))} | "
                     f"{_fmt(c.get('margin'))} | {res} |")
    if sc.baseline and doc.get("baseline_run") is None:
        lines += ["", f"Claims 4 and 5 need the run of {sc.baseline} in the same parent directory; none was found."]
    return lines


def _agents_section(doc: dict) -> list[str]:
    lines = ["## Per agent", "",
             f"Settle time: when ||q_i - q0|| stays below {SETTLE_THRESHOLD_RAD} rad (before the outage); observer "
             "convergence: when ||r_hat - q0|| <= tol_r and ||v_hat - dq0|| <= tol_v hold from then on (before the "
             "outage), re-convergence: the same after the outage, counted from its end; tol_v = 2 (d a0 + omega2) h, "
             "tol_r = 2 (d v0 + omega1) h with d the agent's largest number of G_B hops from the leader, v0, a0 the "
             "largest ||dq0||, ||ddq0||; tail RMS over the last 5 s; chattering: sign changes of each torque "
             "component per second.", "",
             "| agent | settle [s] | outage max err [rad] | tail RMS err [rad] | observer conv. [s] | "
             "observer re-conv. after the outage [s] | tol_r [rad] / tol_v [rad/s] | RMS torque [N m] "
             "| chattering [1/s] |", "|---|---|---|---|---|---|---|---|---|"]
    never = []
    for name, a in doc["per_agent"].items():
        lines.append(f"| {name} | {_fmt(a['settle_time_s'])} | {_fmt(a['outage_max_err_q'])} | "
                     f"{_fmt(a['tail_rms_err_q'])} | {_fmt(a['observer_convergence_s'])} | "
                     f"{_fmt(a['observer_reconvergence_s'])} | {_fmt(a['observer_tol_r'])} / "
                     f"{_fmt(a['observer_tol_v'])} | {_fmt(a['rms_torque'])} | {_fmt(a['chattering_per_s'])} |")
        if any(isinstance(a[k], float) and math.isinf(a[k])
               for k in ("observer_convergence_s", "observer_reconvergence_s")):
            never.append(name)
    if never:
        lines += ["", f"The observers of {', '.join(never)} never stay within their tolerance (inf above): they do "
                  "not converge in this run."]
    return lines


def _actuation_section(actuation: dict, sc) -> list[str]:
    """Each rated joint: its rating, the peak commanded and applied torques, the share of periods
    it saturated; and its velocity against its rating where the model gives one."""
    lines = ["", "## Actuators", "",
             "Torques are means over a communication period; a period counts as saturated when the actuator "
             "clipped the commanded torque at any physics step in it.", "",
             "| agent | joint | rating [N m] | peak commanded [N m] | peak applied [N m] | saturated | "
             "peak velocity / rating [rad/s] |", "|---|---|---|---|---|---|---|"]
    for a in sc.agents:
        doc = actuation.get(f"agent_{a.agent_id}", {})
        limits = doc.get("effort_limit") or [None] * a.model.dof
        vel, vlim = doc.get("peak_velocity") or [None] * a.model.dof, doc.get("velocity_limit") or [None] * a.model.dof
        for j, name in enumerate(a.model.joint_names):
            share = (doc.get("saturated_share") or [None] * a.model.dof)[j]
            lines.append(f"| agent_{a.agent_id} | {name} | {_fmt(limits[j])} | "
                         f"{_fmt((doc.get('peak_commanded') or [None] * a.model.dof)[j])} | "
                         f"{_fmt((doc.get('peak_applied') or [None] * a.model.dof)[j])} | "
                         f"{'-' if share is None else f'{100 * share:.1f} %'} | {_fmt(vel[j])} / {_fmt(vlim[j])} |")
        if doc.get("velocity_exceeded"):
            lines += ["", f"agent_{a.agent_id} exceeded the velocity rating of {', '.join(doc['velocity_exceeded'])}."]
    return lines


def _events_section(events: list) -> list[str]:
    lines = ["", "## Events", "",
             "What the launcher did to the run (DIR/events.jsonl; shaded in the figures). t: simulated time "
             "when it happened; wall: seconds since launch. In lockstep simulated time stands still while a "
             "host is cut off.", "", "| t [s] | wall [s] | event | target |", "|---|---|---|---|"]
    lines += [f"| {_fmt(float(e['t_s']))} | {_fmt(float(e.get('wall_s', float('nan'))))} | {e['kind']}"
              + (f" for {e['for_s']:g} s (wall)" if e.get("for_s") else "") + f" | {e.get('target', '')} |"
              for e in events]
    return lines


def _gains_section(changes: list) -> list[str]:
    lines = ["", "## Live gain changes", "",
             "Set while the run went (`ros2 param set` or `scripts/el ctl`); each holds from step k on (sample "
             "k + 1 is the first it shapes), as the agent recorded it on /el/agent_<i>/gains; marked in the "
             "figures.", "", "| agent | from t [s] | step k | changed | mu | eta | beta | epsilon | omega1 | "
             "omega2 | law |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| agent_{c['agent']} | {_fmt(c['t_s'])} | {c['k']} | {', '.join(c['changed'])} | {_fmt(c['mu'])} | "
              f"{_fmt(c['eta'])} | {_fmt(c['beta'])} | {_fmt(c['epsilon'])} | {_fmt(c['omega1'])} | "
              f"{_fmt(c['omega2'])} | {_law_values(c)} |" for c in changes]
    return lines


def _law_values(change: dict) -> str:
    """A plugin law's live values in a change (``law.NAME``), or a dash for the paper's laws."""
    return ", ".join(f"{n} = {_fmt(v)}" for n, v in law_values_of(change).items()) or "-"


def _operator_section(updates: list, duration_s: float) -> list[str]:
    lines = ["", "## Operator's topology changes", "",
             "Asked of the topology manager while the run went (its services, `scripts/el ctl RUN topology "
             "...`); announced on /el/topology with origin `operator` from the first step not announced yet, "
             "and shaded in the figures like the schedule's outages. `scripts/el run ... --replay-requests "
             "RUN_DIR` repeats them.", "", "| from t [s] | until t [s] | sigma | G_A | G_B |",
             "|---|---|---|---|---|"]
    lines += [f"| {_fmt(u['from_s'])} | {_fmt(min(u['until_s'], duration_s))} | {u['sigma']} | "
              f"{'outage' if u['sensing_outage'] else 'G_A,' + str(u['sigma'])} | "
              f"{'outage' if u['estimate_outage'] else 'G_B,' + str(u['sigma'])} |"
              for u in updates]
    return lines


def network_section(net: dict) -> list[str]:
    """Markdown lines: each host's link, what crossed it, and what the impairments dropped."""
    lines = ["", "## Hosts and links", "",
             f"Deployment `{net.get('deployment')}` on {net.get('subnet')}, {net.get('discovery')} discovery"
             + (f" (server {net['discovery_server']})" if net.get("discovery_server") else "") + ". Counters of "
             "each host's link to the bridge (the veth's own), RTPS packets counted by nftables on that link, and "
             "packets dropped there by random loss and by partitions (out + in).", "",
             "| host | nodes | impairment | RTPS sent / received | link packets tx / rx | link bytes tx / rx | "
             "lost | cut |", "|---|---|---|---|---|---|---|---|"]
    nodes = net.get("nodes", {})
    for name, h in net.get("hosts", {}).items():
        imp = ", ".join(f"{k} {v:g}" for k, v in h.get("impairment", {}).items() if v) or "none"
        rt, ln, d = h.get("rtps", {}), h.get("link", {}), h.get("dropped", {})
        lines.append(f"| {name} | {', '.join(n for n, host in nodes.items() if host == name)} | {imp} | "
                     f"{rt.get('sent_packets', 0)} / {rt.get('received_packets', 0)} | {ln.get('tx_packets', 0)} / "
                     f"{ln.get('rx_packets', 0)} | {ln.get('tx_bytes', 0)} / {ln.get('rx_bytes', 0)} | "
                     f"{d.get('lost_out', 0)} + {d.get('lost_in', 0)} | {d.get('cut_out', 0)} + {d.get('cut_in', 0)} |")
    verdict = ("every host sent and received RTPS on its own link" if net.get("links_carried_rtps")
               else "a host's link carried no RTPS traffic one way: its nodes did not talk over it")
    return [*lines, "", f"Verdict: {verdict}."]


def write_report(rec: Recording, doc: dict, figs: list, out: Path) -> None:
    md = _markdown(rec, doc, figs)
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(_html(md, out))


def _html(md: str, out: Path) -> str:
    """A small Markdown-to-HTML for the report's own constructs, with every image embedded."""
    body: list[str] = []
    table: list[str] = []

    def flush_table():
        if not table:
            return
        rows = [r for r in table if not set(r.replace("|", "").strip()) <= set("-")]
        body.append("<table>")
        for n, row in enumerate(rows):
            cells = [c.strip() for c in row.strip().strip("|").split("|")]
            tag = "th" if n == 0 else "td"
            body.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells) + "</tr>")
        body.append("</table>")
        table.clear()

    in_list = False
    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush_table()
        if line.startswith("- "):
            if not in_list:
                body.append("<ul>")
                in_list = True
            body.append(f"<li>{_inline(line[2:])}</li>")
            continue
        if in_list:
            body.append("</ul>")
            in_list = False
        if line.startswith("!["):
            alt, src = line[2:].split("](")
            data = base64.b64encode((out / src.rstrip(")")).read_bytes()).decode()
            mime = "image/gif" if src.rstrip(")").endswith(".gif") else "image/png"
            body.append(f'<img alt="{html.escape(alt)}" src="data:{mime};base64,{data}">')
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    flush_table()
    if in_list:
        body.append("</ul>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px}"
             "img{max-width:100%}code{background:#eee}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>EL run report</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n" + RENDER_CHECK + "</body></html>\n")


# Once the page has loaded, it says how many of its images the browser could decode (in the
# title and on <body>), so a headless browser's dump of the DOM shows a broken figure.
RENDER_CHECK = """<script>
window.addEventListener("load", function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } }
  document.body.setAttribute("data-images-rendered", ok + "/" + imgs.length);
  document.title = "EL run report: " + ok + " of " + imgs.length + " images rendered";
});
</script>
"""


def _inline(text: str) -> str:
    parts = text.split("`")
    return "".join(f"<code>{html.escape(p)}</code>" if n % 2 else html.escape(p) for n, p in enumerate(parts))


def compare(a_dir: Path, b_dir: Path) -> dict:
    """Largest difference of every agent's series between two runs of the same scenario, and both metrics."""
    a, b = read_recording(Path(a_dir)), read_recording(Path(b_dir))
    if a.scenario.name != b.scenario.name:
        raise AnalysisError(f"{a_dir} ran {a.scenario.name!r} and {b_dir} ran {b.scenario.name!r}: not comparable")
    steps = min(a.traj.t.size, b.traj.t.size)
    diffs = {}
    for c, ag in enumerate(a.scenario.agents):
        diffs[f"agent_{ag.agent_id}"] = {
            name: float(np.nanmax(np.abs(getattr(a.traj, name)[:steps, c] - getattr(b.traj, name)[:steps, c])))
            for name in ("q", "dq", "r_hat", "v_hat")}
    ma = metrics(a.traj, a.scenario, a.mode)
    mb = metrics(b.traj, b.scenario, b.mode)
    doc: dict[str, Any] = {"a": str(a_dir), "b": str(b_dir), "max_abs_difference": diffs,
           "claims": [{"id": x["id"], "a": x["measured"], "b": y["measured"], "a_pass": x["pass"], "b_pass": y["pass"]}
                      for x, y in zip(ma["claims"], mb["claims"])],
           "summary": {k: {"a": ma["summary"][k], "b": mb["summary"].get(k)} for k in ma["summary"]},
           "real_time_factor": {"a": a.real_time_factor, "b": b.real_time_factor}}
    out = RunDir(a_dir).analysis
    out.mkdir(parents=True, exist_ok=True)
    lines: list[str] = [f"# {a_dir} ({a.mode}) against {b_dir} ({b.mode})", "", "## Largest difference per agent", "",
             "| agent | q [rad] | dq [rad/s] | r_hat [rad] | v_hat [rad/s] |", "|---|---|---|---|---|"]
    lines += [f"| {n} | " + " | ".join(_fmt(v[k]) for k in ("q", "dq", "r_hat", "v_hat")) + " |"
              for n, v in diffs.items()]
    lines += ["", "## Claims", "", "| claim | A | B |", "|---|---|---|"]
    lines += [f"| {c['id']} | {_fmt(c['a'])} ({_fmt(c['a_pass'])}) | {_fmt(c['b'])} ({_fmt(c['b_pass'])}) |"
              for c in doc["claims"]]
    lines += ["", "## Summary", "", "| measure | A | B |", "|---|---|---|"]
    lines += [f"| {k} | {_fmt(v['a'])} | {_fmt(v['b'])} |" for k, v in doc["summary"].items()]
    (out / f"compare-{Path(b_dir).name}.md").write_text("\n".join(lines) + "\n")
    (out / f"compare-{Path(b_dir).name}.json").write_text(dumps(doc))
    return doc


def draw_floor_study(rows: list, path: Path) -> None:
    """The floor study's figure (``scripts/el study floor``), drawn on demand as the report's are."""
    from el_analysis.study_figures import floor_figure  # matplotlib only for a command that draws
    floor_figure(rows, path)


def draw_gain_study(rows: list, path: Path, scenario: str) -> None:
    """The gain study's figure (``scripts/el study gains``), drawn on demand as the report's are."""
    from el_analysis.study_figures import gain_study_figure  # matplotlib only for a command that draws
    gain_study_figure(rows, path, scenario)


def draw_delay_study(rows: list, path: Path, scenario: str) -> None:
    """The delay study's figure (``scripts/el study delay``), drawn on demand as the report's are."""
    from el_analysis.study_figures import delay_study_figure  # matplotlib only for a command that draws
    delay_study_figure(rows, path, scenario)


def draw_netsweep(rows: list[dict], path: Path, scenario: str) -> None:
    """The network sweep's figure (``scripts/el netsweep``), drawn on demand as the report's are."""
    from el_analysis.study_figures import netsweep_figure  # matplotlib only for a command that draws
    netsweep_figure(rows, path, scenario)
