"""The report's figures (matplotlib, Agg backend: no display needed), one per question a reader
asks. Agent i has the same colour in every figure; the leader is black; the G_B outage is shaded."""
from __future__ import annotations

from pathlib import Path
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from el_experiment.metrics import outage_window, stacked_errors  # noqa: E402

DPI = 110


def agent_colour(index: int):
    return plt.get_cmap("tab10")(index % 10)


def _shade(ax, sc) -> None:
    ow = outage_window(sc)
    if ow:
        ax.axvspan(ow[0], min(ow[1], sc.duration_s), color="0.85", zorder=0, label="G_B outage")


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    return name


def _joint_figure(rec, out: Path, name: str, attr: str, lead_attr: str, unit: str, symbol: str) -> str:
    sc, tr = rec.scenario, rec.traj
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j, ax in enumerate(axes):
        _shade(ax, sc)
        for c, a in enumerate(sc.agents):
            ax.plot(tr.t, getattr(tr, attr)[:, c, j], color=agent_colour(c), lw=0.9, label=f"agent {a.agent_id}")
        ax.plot(tr.t, getattr(tr, lead_attr)[:, j], color="k", lw=1.4, ls="--", label="leader")
        ax.set_ylabel(f"{symbol}({j + 1}) [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=4, fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out, name)


def errors_figure(rec, out: Path) -> str:
    sc, tr = rec.scenario, rec.traj
    fig, ax = plt.subplots(figsize=(9, 4.5))
    _shade(ax, sc)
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
        _shade(ax, sc)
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
    for u in rec.topology:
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
    _shade(ax, rec.scenario)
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
    if rec.scenario.controller.epsilon:
        figs.append((tail_zoom_figure(rec, out), "Continuous controller: the last 2 s magnified"))
    return figs
