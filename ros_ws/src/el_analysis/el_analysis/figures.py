"""The report's figures (matplotlib, Agg backend: no display needed), one per question a reader
asks. Agent i has the same colour in every figure; the leader is black; the G_B outage is shaded."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

from el_analysis.recording import event_spans, outage_spans, topology_segments
from el_core.models import TwoLinkArm
from el_core.scene import World
from el_experiment.metrics import CLAIM3_WINDOW_S, CLAIM4_SETTLE_FRACTION, outage_window, stacked_errors, summary
from el_experiment.scenario import team_reach

DPI = 110
# How a span of el_analysis.recording.event_spans begins, in a figure's legend.
SPAN_WORDS = {"kill": "killed", "died": "died", "repair": "paused past its lease, started again"}


def agent_colour(index: int):
    return plt.get_cmap("tab10")(index % 10)


def _shade(ax, sc, events=(), gain_changes=(), outages=None) -> None:
    """The G_B and G_A outages (as /el/topology announced them, ``outages``: the scheduled ones and
    an operator's alike; without a record, the scenario's G_B outage), what the launcher did:
    partitions (hatched; a line in lockstep, where simulated time stood still while the host was
    cut off) and kills (a red line), and the agents' live gain changes (a dash-dotted line in the
    agent's colour)."""
    if outages is None:
        ow = outage_window(sc)
        outages = [("estimate", ow[0], ow[1], "schedule")] if ow else []
    for family, t0, t1, origin in outages:
        if t0 < sc.duration_s:
            # A run cut before the outage has none to shade (an inverted span would cover its end).
            name = ("G_B" if family == "estimate" else "G_A") + " outage" + (" (operator)" if origin == "operator"
                                                                             else "")
            ax.axvspan(t0, min(t1, sc.duration_s), color="0.85" if family == "estimate" else "#f3dcc4", zorder=0,
                       label=name)
    for kind, target, t0, t1 in event_spans(list(events), sc.duration_s):
        if kind == "partition":
            if t1 - t0 > sc.period_s:
                ax.axvspan(t0, t1, facecolor="none", edgecolor="tab:purple", hatch="//", zorder=0,
                           label=f"{target} partitioned")
            else:
                ax.axvline(t0, color="tab:purple", ls="--", lw=1, label=f"{target} partitioned (run paused)")
        else:
            ax.axvline(t0, color="tab:red", ls=":", lw=1.5, label=f"{target} {SPAN_WORDS.get(kind, 'died')}")
            if t1 < sc.duration_s:
                ax.axvline(t1, color="tab:green", ls=":", lw=1.5, label=f"{target} started again")
    ids = [a.agent_id for a in sc.agents]
    for c in gain_changes:
        what = ", ".join(f"{n} = {c[n]:g}" for n in c["changed"] if n in c)
        ax.axvline(c["t_s"], color=agent_colour(ids.index(c["agent"]) if c["agent"] in ids else 0), ls="-.", lw=1.2,
                   label=f"agent {c['agent']}: {what}")


def _outages(rec) -> list | None:
    """Every outage of the bag's topology record, None for a bag without one."""
    if not rec.topology:
        return None
    return [(f, *span) for f in ("estimate", "sensing") for span in outage_spans(rec, f)]


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    return name


def _joint_figure(rec, out: Path, name: str, attr: str, lead_attr: str, unit: str, symbol: str) -> str:
    """One panel per joint (every joint of the team: two for the paper's arms, six or seven for
    the robot teams), each agent in its colour, the leader dashed."""
    sc, tr = rec.scenario, rec.traj
    p = tr.q.shape[2]
    fig, axes = plt.subplots(p, 1, figsize=(9, 3 * p if p <= 2 else 1.6 * p + 1), sharex=True, squeeze=False)
    axes = axes[:, 0]
    names = sc.agents[0].model.joint_names
    for j, ax in enumerate(axes):
        _shade(ax, sc, rec.events, rec.gain_changes, _outages(rec))
        for c, a in enumerate(sc.agents):
            ax.plot(tr.t, getattr(tr, attr)[:, c, j], color=agent_colour(c), lw=0.9, label=f"agent {a.agent_id}")
        ax.plot(tr.t, getattr(tr, lead_attr)[:, j], color="k", lw=1.4, ls="--", label="leader")
        ax.set_ylabel(f"{symbol}({j + 1}) [{unit}]" if p <= 2 else f"{symbol}({j + 1})\n[{unit}]")
        if p > 2 and len({a.model.joint_names[j] for a in sc.agents}) == 1:
            ax.set_title(names[j], fontsize=8, loc="left", pad=2)
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=6 if p > 2 else 4, fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out, name)


def errors_figure(rec, out: Path) -> str:
    sc, tr = rec.scenario, rec.traj
    fig, ax = plt.subplots(figsize=(9, 4.5))
    _shade(ax, sc, rec.events, rec.gain_changes, _outages(rec))
    for c, a in enumerate(sc.agents):
        ax.semilogy(tr.t, np.linalg.norm(tr.q[:, c] - tr.q0, axis=1) + 1e-12, color=agent_colour(c), lw=0.9,
                    label=f"agent {a.agent_id}")
    ax.semilogy(tr.t, stacked_errors(tr)["err_q"] + 1e-12, color="k", lw=1.3, label="stacked ||q - 1 q0||")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||q_i - q0|| [rad]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(ncol=3, fontsize=8)
    return _save(fig, out, "errors.png")


def observers_figure(rec, out: Path) -> str:
    sc, tr = rec.scenario, rec.traj
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, (attr, lead, label) in zip(axes, (("r_hat", "q0", "||r_hat_i - q0|| [rad]"),
                                              ("v_hat", "dq0", "||v_hat_i - dq0|| [rad/s]"))):
        _shade(ax, sc, rec.events, rec.gain_changes, _outages(rec))
        for c, a in enumerate(sc.agents):
            ax.semilogy(tr.t, np.linalg.norm(getattr(tr, attr)[:, c] - getattr(tr, lead), axis=1) + 1e-12,
                        color=agent_colour(c), lw=0.9, label=f"agent {a.agent_id}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(ncol=5, fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out, "observers.png")


def switching_figure(rec, out: Path) -> str:
    sc = rec.scenario
    fig, ax = plt.subplots(figsize=(9, 2.8))
    xs, ys = [], []
    for u in topology_segments(rec.topology):
        end = min(u.until_s, sc.duration_s)
        xs += [u.from_s, end]
        ys += [u.sigma, u.sigma]
        for outage, y, colour in ((u.estimate_outage, 0.2, "tab:red"), (u.sensing_outage, 0.4, "tab:orange")):
            if outage:
                ax.plot([u.from_s, end], [y, y], color=colour, lw=6, solid_capstyle="butt")
    ax.plot(xs, ys, color="tab:blue", lw=1.5, label="sigma(t)")
    ax.plot([], [], color="tab:red", lw=6, label="G_B empty (outage)")
    ax.set_xlim(0, sc.duration_s)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("graph index sigma")
    n = max([u.sigma for u in rec.topology] or [1])
    ax.set_yticks(range(1, n + 1))
    ax.set_ylim(0, n + 0.5)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    return _save(fig, out, "switching.png")


def baseline_figure(rec, base, out: Path) -> str:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    _shade(ax, rec.scenario, rec.events, rec.gain_changes, _outages(rec))
    for r, colour in ((base, "tab:gray"), (rec, "tab:blue")):
        ax.semilogy(r.traj.t, stacked_errors(r.traj)["err_q"] + 1e-12, color=colour, lw=1.1,
                    label=f"{r.scenario.name}: mu = {r.scenario.controller.mu:g}"
                    + (f", epsilon = {r.scenario.controller.epsilon:g}" if r.scenario.controller.epsilon else ""))
        ax.semilogy(r.traj.t, stacked_errors(r.traj)["err_dq"] + 1e-12, color=colour, lw=0.8, ls=":",
                    label=f"{r.scenario.name}: velocity error")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("stacked error [rad], [rad/s]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, out, "against_baseline.png")


def claims_side_by_side_figure(rec, base, out: Path) -> str:
    """This run and its baseline side by side, stacked err_q with the quantities claims 4 and 5
    measure drawn on it: the outage ball (the largest error in the outage), the settling time
    (error below 20 % of its initial value from then on), the tail RMS of the last 5 s."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, r, colour in ((axes[0], rec, "tab:blue"), (axes[1], base, "tab:gray")):
        sc = r.scenario
        valid = r.traj.t < sc.duration_s - 1e-9
        t, err = r.traj.t[valid], stacked_errors(r.traj)["err_q"][valid]
        s = summary(r.traj, sc)
        _shade(ax, sc, rec.events, rec.gain_changes, _outages(rec))
        ax.semilogy(t, err + 1e-12, color=colour, lw=1.0, label="stacked ||q - q0||")
        ow = outage_window(sc)
        if ow and np.isfinite(s["err_q_outage_max"]):
            ax.hlines(s["err_q_outage_max"], ow[0], ow[1], colors="tab:red", lw=1.5,
                      label=f"outage ball {s['err_q_outage_max']:.3g} rad")
        ax.axhline(CLAIM4_SETTLE_FRACTION * s["err_q_initial"], color="k", lw=0.6, ls=":",
                   label=f"{CLAIM4_SETTLE_FRACTION:.0%} of err_q(0)")
        if np.isfinite(s["settle_q_s"]):
            ax.axvline(s["settle_q_s"], color="tab:green", lw=1.2, ls="--", label=f"settled at {s['settle_q_s']:.2f} s")
        # The tail is drawn only where it means what claim 5 says: after the outage and its recovery.
        if np.isfinite(s["err_q_tail_rms"]) and sc.duration_s >= (ow[1] if ow else 0.0) + CLAIM3_WINDOW_S:
            ax.hlines(s["err_q_tail_rms"], sc.duration_s - CLAIM3_WINDOW_S, sc.duration_s, colors="tab:purple",
                      lw=1.5, label=f"tail RMS {s['err_q_tail_rms']:.3g} rad")
        ax.set_xlim(0.0, sc.duration_s)
        ax.set_title(f"{sc.name}: mu = {sc.controller.mu:g}"
                     + (f", epsilon = {sc.controller.epsilon:g}" if sc.controller.epsilon else ""))
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("stacked error [rad]")
    return _save(fig, out, "claims_side_by_side.png")


def tail_zoom_figure(rec, out: Path) -> str:
    sc, tr = rec.scenario, rec.traj
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    sel = tr.t >= sc.duration_s - 2.0
    for j, ax in enumerate(axes):
        for c, a in enumerate(sc.agents):
            ax.plot(tr.t[sel], tr.q[sel, c, j] - tr.q0[sel, j], color=agent_colour(c), lw=0.9,
                    label=f"agent {a.agent_id}")
        ax.set_ylabel(f"q_i({j + 1}) - q0({j + 1}) [rad]")
        ax.grid(alpha=0.3)
    axes[0].set_title("last 2 s, magnified: the residual error of the continuous controller")
    axes[0].legend(ncol=5, fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out, "tail_zoom.png")


MAX_FRAMES = 60  # about 80 ms of drawing and GIF quantizing each: the animation costs ~5-10 s of an analysis
FRAME_EVERY_S = 0.25


MAX_3D_VIEWS = 8
"""Agents drawn in the 3-D animation (one view each); the rest are in the error plot only."""


def _planar_axes(fig, grid, sc, world):
    """The two-link arms in their plane, side by side in one axes."""
    reach, xs = world.reach, [world.base(a.agent_id)[0] for a in sc.agents]
    ax = fig.add_subplot(grid)
    ax.set_xlim(min(xs) - reach * 1.1, max(xs) + reach * 1.1)
    ax.set_ylim(-reach * 1.1, reach * 1.1)
    ax.set_xticks(xs, [f"agent {a.agent_id}" for a in sc.agents])
    ax.set_yticks([])
    ax.set_aspect("equal")
    return ax


def _spatial_axes(fig, cell, agent_id: int, reach: float):
    """One agent's arm in 3-D, in its own base frame (a cube of twice its reach, z up)."""
    ax = fig.add_subplot(cell, projection="3d")
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_zlim(-0.3 * reach, 1.1 * reach)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_zticks([])
    ax.set_box_aspect((1.0, 1.0, 0.7))
    ax.view_init(elev=20, azim=-60)
    ax.set_title(f"agent {agent_id}", fontsize=9, pad=0)
    return ax


def _set_line(line, points: np.ndarray, planar: bool) -> None:
    line.set_data(points[:, 0], points[:, 1])
    if not planar:
        line.set_3d_properties(points[:, 2])


def _arm_lines(sc, world):
    """The figure, the error axes, and per drawn agent (column, its axes, the base offset)."""
    planar = all(isinstance(a.model, TwoLinkArm) for a in sc.agents)
    if planar:
        fig = plt.figure(figsize=(10, 3.6))
        grid = fig.add_gridspec(1, 2, width_ratios=[2.2, 1])
        ax = _planar_axes(fig, grid[0], sc, world)
        title = ax.set_title("")
        return fig, fig.add_subplot(grid[1]), [(c, ax, a.agent_id) for c, a in enumerate(sc.agents)], title, True
    shown = list(enumerate(sc.agents))[:MAX_3D_VIEWS]
    fig = plt.figure(figsize=(max(10.0, 2.2 * len(shown)), 5.2))
    grid = fig.add_gridspec(2, len(shown), height_ratios=[1.3, 1])
    views = [(c, _spatial_axes(fig, grid[0, k], a.agent_id, a.model.reach), 1) for k, (c, a) in enumerate(shown)]
    title = fig.suptitle("")
    return fig, fig.add_subplot(grid[1, :]), views, title, False


def arms_animation(rec, out: Path) -> list[str]:
    """The arms moving (agent i in its colour, the leader's pose with agent i's links as a grey
    ghost) above or beside the stacked tracking error with a cursor: arms.gif (Pillow), and
    arms.mp4 too where ffmpeg exists. The two-link arms stand side by side in their plane; any
    other team is drawn in 3-D from its forward kinematics (``EulerLagrangeModel.link_points``),
    one view per agent. Returns the file names written."""
    sc, tr = rec.scenario, rec.traj
    valid = np.nonzero(~np.isnan(tr.q[:, :, 0]).any(axis=1))[0]
    stride = max(round(FRAME_EVERY_S / sc.period_s), int(np.ceil(valid.size / MAX_FRAMES)), 1)
    frames = valid[::stride]
    world = World.for_reach(team_reach(sc))
    err = stacked_errors(tr)["err_q"]
    fig, ax_err, views, title, planar = _arm_lines(sc, world)
    ghosts = [ax.plot([], [], color="0.6", lw=1.5, ls="--")[0] for _, ax, _ in views]
    arms = [ax.plot([], [], color=agent_colour(c), lw=3, marker="o", ms=3)[0] for c, ax, _ in views]
    ok = ~np.isnan(err)
    # Redrawn in every frame: at most ~2000 points (the largest of each bucket, so peaks stay).
    t_ok, e_ok = tr.t[ok], err[ok]
    bucket = max(1, t_ok.size // 2000)
    cut = t_ok.size // bucket * bucket
    if bucket > 1 and cut:
        t_ok, e_ok = t_ok[:cut:bucket], e_ok[:cut].reshape(-1, bucket).max(axis=1)
    ax_err.semilogy(t_ok, e_ok + 1e-12, color="k", lw=0.8)
    _shade(ax_err, sc, rec.events, rec.gain_changes, _outages(rec))
    ax_err.set_xlim(0.0, sc.duration_s)
    ax_err.set_xlabel("t [s]")
    ax_err.set_title("stacked ||q - q0|| [rad]")
    cursor = ax_err.axvline(0.0, color="tab:red", lw=1.0)
    fig.tight_layout()

    def draw(k):
        for n, (c, _, place) in enumerate(views):
            model = sc.agents[c].model
            _set_line(arms[n], np.array(world.placed(place, model.link_points(tr.q[k, c]))), planar)
            ghost = (np.array(world.placed(place, model.link_points(tr.q0[k])))
                     if not np.isnan(tr.q0[k]).any() else np.empty((0, 3)))
            _set_line(ghosts[n], ghost, planar)
        title.set_text(f"t = {tr.t[k]:5.2f} s (grey: the leader's pose)")
        cursor.set_xdata([tr.t[k], tr.t[k]])
        return arms + ghosts + [title, cursor]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    written = ["arms.gif"]
    anim.save(out / "arms.gif", writer=PillowWriter(fps=10), dpi=80)
    if shutil.which("ffmpeg"):
        anim.save(out / "arms.mp4", writer=FFMpegWriter(fps=10), dpi=80)
        written.append("arms.mp4")
    plt.close(fig)
    return written


def pace_figure(rec, out: Path) -> str | None:
    """Wall seconds per simulated second over the run (the launcher's DIR/timeline.json, in bins of
    0.25 simulated s): the cost of the network; in lockstep a partition is a peak (time stood still)."""
    rows = (rec.timeline or {}).get("wall_per_simulated_s") or []
    rows = [r for r in rows if isinstance(r, list) and len(r) == 2 and all(isinstance(x, (int, float)) for x in r)]
    if len(rows) < 2:
        return None
    fig, ax = plt.subplots(figsize=(10, 3.2))
    ax.step([r[0] for r in rows], [r[1] for r in rows], where="mid", color="k", lw=1)
    _shade(ax, rec.scenario, rec.events, rec.gain_changes, _outages(rec))
    ax.axhline(1.0, color="0.5", ls=":", lw=1, label="real time")
    ax.set_yscale("log")
    ax.set_xlim(0, rec.scenario.duration_s)
    ax.set_xlabel("t [s] (simulated)")
    ax.set_ylabel("wall s per simulated s")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, out, "pace.png")


def draw_all(rec, out: Path, baseline=None) -> list[tuple[str, str]]:
    """Every figure that applies to this run, as (file name, title)."""
    figs = [(_joint_figure(rec, out, "positions.png", "q", "q0", "rad", "q"),
             "Joint positions q(1), q(2) of every agent and the leader"),
            (_joint_figure(rec, out, "velocities.png", "dq", "dq0", "rad/s", "dq"),
             "Joint velocities dq(1), dq(2) of every agent and the leader"),
            (errors_figure(rec, out), "Tracking errors ||q_i - q0|| (log scale)"),
            (observers_figure(rec, out), "Observer errors of r_hat and v_hat (log scale)"),
            (switching_figure(rec, out), "Switching signal sigma(t) and the G_B outage")]
    if baseline is not None:
        figs.append((baseline_figure(rec, baseline, out), f"This run against {baseline.scenario.name} (mu = "
                     f"{baseline.scenario.controller.mu:g})"))
        figs.append((claims_side_by_side_figure(rec, baseline, out),
                     f"Side by side with {baseline.scenario.name}: what claims 4 and 5 measure (outage ball, "
                     "settling time, tail RMS)"))
    if rec.scenario.controller.epsilon:
        figs.append((tail_zoom_figure(rec, out), "Continuous controller: the last 2 s magnified"))
    pace = pace_figure(rec, out)
    if pace:
        figs.append((pace, "Wall time per simulated second (a lockstep partition is a peak)"))
    figs.append((arms_animation(rec, out)[0], "The arms moving, and the tracking error (animation)"))
    return figs


def draw_soak(doc: dict, path: Path) -> None:
    """A soak's samples (el_bringup.studies.soak, DIR/soak.json) against wall time: each node's resident
    memory, its CPU per simulated second, the agents' p99 lateness (realtime) or simulated time
    (lockstep), and the bag's size."""
    rows = doc["samples"]
    wall = [r["wall_s"] / 60 for r in rows]
    names = sorted({n for r in rows for n in r["nodes"]})
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for name in names:
        axes[0].plot(wall, [r["nodes"].get(name, {}).get("rss_mb", math.nan) for r in rows], label=name)
        cpu = doc["cpu_per_simulated_s"].get(name, [])
        axes[1].plot(wall[1:1 + len(cpu)], [math.nan if c is None else c for c in cpu], label=name)
        if doc["mode"] == "realtime":
            axes[2].plot(wall, [(r["nodes"].get(name, {}).get("lateness") or {}).get("lateness_p99_ms", math.nan)
                                for r in rows], label=name)
    if doc["mode"] != "realtime":
        axes[2].plot(wall, [math.nan if r["sim_s"] is None else r["sim_s"] for r in rows], color="k")
    axes[3].plot(wall, [r["bag_bytes"] / 2 ** 20 for r in rows], color="k")
    axes[0].set_ylabel("resident memory [MB]")
    axes[0].legend(fontsize=7, ncol=4)
    axes[1].set_ylabel("CPU s per simulated s")
    axes[2].set_ylabel("p99 step lateness [ms]" if doc["mode"] == "realtime" else "simulated time [s]")
    axes[3].set_ylabel("bag on disk [MiB]")
    axes[3].set_xlabel("wall time [min]")
    fig.suptitle(f"{doc['scenario']}: {doc['mode']} soak, {doc['simulated_s']:g} s simulated in "
                 f"{doc['wall_s'] / 60:.1f} min: "
                 f"{'interrupted' if doc.get('interrupted') else 'flat' if doc['flat'] else 'NOT flat'}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
