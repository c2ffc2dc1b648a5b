"""The studies' figures (floor, gains, delay, netsweep), as a paper takes them: PNG at 300 dpi
with PDF and SVG beside it, mathtext labels, and tick labels on every panel."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

PAPER_DPI = 300
FORMATS = ("png", "pdf", "svg")
ERR_Q = r"$\max_t \|q(t) - q_0(t)\|_2$"


def save_figure(fig, path: Path) -> list[Path]:
    """``fig`` at ``path`` (a .png, 300 dpi) and as .pdf and .svg beside it; the paths written."""
    fig.tight_layout()
    written = []
    for fmt in FORMATS:
        target = path.with_suffix(f".{fmt}")
        fig.savefig(target, dpi=PAPER_DPI)
        written.append(target)
    plt.close(fig)
    return written


def readable_log(ax) -> None:
    """Tick labels on each log axis of ``ax`` whatever its span: under a decade a log axis has
    no major tick to label, so 1, 2 and 5 of each decade are labelled (under a factor of 3, the
    axis turns linear); minor labels stay off, as they overlap on small panels."""
    for axis, limits, scale in ((ax.xaxis, ax.get_xlim(), ax.set_xscale), (ax.yaxis, ax.get_ylim(), ax.set_yscale)):
        if axis.get_scale() != "log":
            continue
        lo, hi = sorted(limits)
        if lo > 0 and hi / lo < 3:
            scale("linear")
            continue
        if lo > 0 and hi / lo < 100:
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
        axis.set_minor_formatter(NullFormatter())


def floor_figure(rows, path: Path) -> None:
    """The floor study's figure: RMS stacked err_q over the last 5 s against the physics step,
    one line per variant (log-log)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for variant in dict.fromkeys(r.variant for r in rows):
        sel = [r for r in rows if r.variant == variant]
        ax.loglog([r.physics_step_s * 1e3 for r in sel], [r.rms_err_q for r in sel], "o-", label=variant)
    ax.set_xlabel("physics step [ms]")
    ax.set_ylabel(r"RMS of $\|q - q_0\|_2$ over the last 5 s [rad]")
    ax.set_title("Where the tracking floor comes from")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def gain_study_figure(rows, path: Path, scenario: str) -> None:
    """The gain study: per gain (a row of panels), the tail error, the observers' tail error and
    the outage ball against the gain's value (log-log), its certified boundary dashed, each run
    green where claims 1-3 hold and red where one fails."""
    gains = list(dict.fromkeys(r.gain for r in rows))
    panels = (("tail_err_q", f"tail {ERR_Q} [rad]"), ("tail_err_rhat", r"tail $\max_t \|\hat r(t) - q_0(t)\|_2$ [rad]"),
              ("outage_ball", "outage ball [rad]"))
    fig, axes = plt.subplots(len(gains), 3, figsize=(11, 2.6 * len(gains)), squeeze=False)
    for row_axes, gain in zip(axes, gains):
        sel = [r for r in rows if r.gain == gain]
        for ax, (key, label) in zip(row_axes, panels):
            xs, ys = [r.value for r in sel], [max(getattr(r, key), 1e-12) for r in sel]
            ax.loglog(xs, ys, "-", color="0.6", lw=1)
            ok = [all(v is not False for k, v in r.claims.items() if k in (1, 2, 3)) for r in sel]
            ax.scatter(xs, ys, c=["tab:green" if o else "tab:red" for o in ok], zorder=3, s=22)
            if sel and math.isfinite(sel[0].boundary) and sel[0].boundary > 0:
                ax.axvline(sel[0].boundary, color="k", ls="--", lw=1)
            ax.set_xlabel(gain)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
            readable_log(ax)
    fig.suptitle(f"{scenario}: each gain across its certified boundary (dashed); green: claims 1-3 hold")
    save_figure(fig, path)


def delay_study_figure(rows, path: Path, scenario: str) -> None:
    """The delay study: tail error and outage ball against the one-way delay, one line per
    communication period, dashed with the compensation; hollow markers where claim 1 or 2 fails."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in ((axes[0], "tail_err_q", f"tail {ERR_Q} [rad]"),
                           (axes[1], "outage_ball", "outage ball [rad]")):
        for (period, comp), colour in zip(sorted({(r.period_s, r.compensate) for r in rows}),
                                          ("tab:blue", "tab:cyan", "tab:red", "tab:orange")):
            sel = sorted((r for r in rows if r.period_s == period and (r.compensate == comp or not r.delay_steps)),
                         key=lambda r: r.delay_s)
            xs = [r.delay_s * 1e3 for r in sel]
            ys = [min(max(getattr(r, key), 1e-6), 1e3) for r in sel]
            ax.semilogy(xs, ys, "--" if comp else "-", color=colour,
                        label=f"h = {period * 1e3:g} ms" + (", compensated" if comp else ""))
            for x, y, r in zip(xs, ys, sel):
                ax.plot(x, y, "o", color=colour, mfc=colour if r.holds_1_and_2 else "none")
        ax.set_xlabel("one-way delay [ms]")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{scenario}: delay on every received sample (filled: claims 1 and 2 hold)")
    save_figure(fig, path)


def _grid(cells: list[dict], delays: list, losses: list, key: str) -> np.ndarray:
    """``key`` of each (loss, delay) cell, NaN where missing or not finite."""
    out = np.full((len(losses), len(delays)), np.nan)
    for r in cells:
        v = r.get(key)
        if v is not None and np.isfinite(v):
            out[losses.index(r["loss_percent"]), delays.index(r["delay_ms"])] = v
    return out


def netsweep_figure(rows: list[dict], path: Path, scenario: str) -> None:
    """Heatmaps over delay (columns) by loss (rows): the tail RMS error with the claims held
    written in each cell, and the outage ball; one column of panels per compensation setting.
    The single-host baseline (first row) is in the title; a blank cell is a run that gave none."""
    base, cells = rows[0], rows[1:]
    delays = sorted({r["delay_ms"] for r in cells})
    losses = sorted({r["loss_percent"] for r in cells})
    settings = sorted({bool(r.get("compensated")) for r in cells})
    fig, axes = plt.subplots(2, len(settings), figsize=(4.6 * len(settings) + 1.0, 7.5), squeeze=False)
    panels = (("tail_rms_err_q", r"tail RMS of $\|q - q_0\|_2$ [rad], log$_{10}$"),
              ("outage_max_err_q", r"outage ball $\max \|q - q_0\|_2$ [rad], log$_{10}$"))
    for col, comp in enumerate(settings):
        sel = [r for r in cells if bool(r.get("compensated")) == comp]
        for row, (key, label) in enumerate(panels):
            ax = axes[row][col]
            with np.errstate(divide="ignore", invalid="ignore"):
                values = np.log10(_grid(sel, delays, losses, key))
            image = ax.imshow(values, origin="lower", aspect="auto", cmap="viridis")
            fig.colorbar(image, ax=ax, label=label)
            ax.set_xticks(range(len(delays)), [f"{d:g}" for d in delays])
            ax.set_yticks(range(len(losses)), [f"{x:g}" for x in losses])
            ax.set_xlabel("delay per link [ms]")
            ax.set_ylabel("loss per link [%]")
            ax.set_title("compensated" if comp else "not compensated", fontsize=9)
            if row == 0:
                for r in sel:
                    ax.text(delays.index(r["delay_ms"]), losses.index(r["loss_percent"]),
                            f"{r['claims_held']}/{r['claims_checked']}", ha="center", va="center", fontsize=8,
                            color="white")
    baseline = base.get("tail_rms_err_q")
    shown = f"{baseline:.3g} rad" if baseline is not None and np.isfinite(baseline) else "none"
    fig.suptitle(f"{scenario}: realtime, every agent on its own host; claims held per cell; one host: tail "
                 f"RMS {shown}, claims {base.get('claims_held')}/{base.get('claims_checked')}", fontsize=9)
    save_figure(fig, path)
