"""What the commands print: claims, a finished run, an analysed bag. No argument parsing here."""
from __future__ import annotations

import sys

from el_bringup.launcher import RunResult
from el_experiment.run_dir import RunDir


def print_claims(doc: dict) -> None:
    """One line per claim of a metrics document, starred where the scenario claims it. FAIL means
    a claim the scenario expects failed; the others say "not claimed for this scenario"."""
    for c in doc["claims"]:
        claimed = c.get("claimed", True)
        if c["pass"] is None:
            mark = "n/a (run ends before the claim's window)"
        elif claimed:
            mark = "PASS" if c["pass"] else "FAIL"
        else:
            mark = f"not claimed for this scenario ({'holds' if c['pass'] else 'does not hold'})"
        star = "*" if claimed else " "
        measured, margin = c["measured"], c.get("margin")
        shown = "-" if measured is None else f"{measured:.4g}"
        inside = "" if margin is None or margin != margin else f" (margin {margin:+.3g})"
        print(f"   {star}claim {c['id']}: {mark}  measured {shown}{inside}  {c['text']}")


def print_network(doc: dict) -> None:
    """Per host of a deployed run: RTPS packets sent and received on its link, and what the
    impairments and partitions dropped."""
    print(f"  network {doc['deployment']} ({doc['subnet']}, {doc['discovery']} discovery):")
    for name, h in doc["hosts"].items():
        imp = h["impairment"]
        shown = ", ".join(f"{k} {v:g}" for k, v in imp.items() if v) or "no impairment"
        d = h["dropped"]
        print(f"    {name:<12} RTPS sent {h['rtps'].get('sent_packets', 0):>8}  received "
              f"{h['rtps'].get('received_packets', 0):>8}  link tx/rx {h['link'].get('tx_packets', 0)}/"
              f"{h['link'].get('rx_packets', 0)} pkts  lost {d.get('lost_out', 0)}+{d.get('lost_in', 0)}  "
              f"cut {d.get('cut_out', 0)}+{d.get('cut_in', 0)}  ({shown})")
    if not doc["links_carried_rtps"]:
        print("    warning: a host's link carried no RTPS traffic one way", file=sys.stderr)


def print_run(sc, result: RunResult) -> None:
    """The end of a distributed run: lost messages, wall time, real-time factor, claims."""
    for topic, (sent, kept) in result.lost.items():
        print(f"error: the bag lost messages on {topic}: {sent} published, {kept} recorded", file=sys.stderr)
    if result.launch.interrupted:
        print(f"{sc.name}: interrupted; the bag in {RunDir(result.out).bag} is complete up to the stop"
              + ("" if result.lost else " (every published message is in it)"), file=sys.stderr)
    for line in result.conflicts:
        print(f"error: {line}; this run may differ from a clean one", file=sys.stderr)
    for line in result.refused:
        print(f"note: {line} (see its log); none reached its state", file=sys.stderr)
    for line in result.rate_problems:
        print(f"warning: the run did not hold its realtime rate: {line}", file=sys.stderr)
    for node, t in result.launch.killed.items():
        print(f"error: {node} died: killed by the deployment at t = {t:.3f} s; the other nodes went on"
              + ("" if result.metrics else " (no metrics: its own record is gone; the bag holds what it published)"),
              file=sys.stderr)
    if result.launch.network is not None:
        print_network(result.launch.network)
    doc = result.metrics
    if doc is None:
        return
    print(f"{sc.name}: {doc['mode']} run done in {result.launch.wall_s:.1f} s (real-time factor "
          f"{doc['real_time_factor']:.2f}) -> {result.out}/metrics.json")
    print_controllers(doc.get("controllers") or {})
    print_claims(doc)


def print_controllers(controllers: dict) -> None:
    """Which law each agent ran, and which of them used a model of its arm (their nominal one)."""
    by_law: dict[tuple, list[str]] = {}
    for name, law in controllers.items():
        if law:
            by_law.setdefault((law["type"], law["uses_model"]), []).append(name.removeprefix("agent_"))
    for (law, uses_model), ids in sorted(by_law.items()):
        print(f"  controller {law} on agents {', '.join(ids)}: "
              + ("uses each agent's nominal model" if uses_model else "model-free"))
