"""metrics.json: per-second error maxima and the five claims of the reference experiment, from sampled series.

Pure numpy; the reference run, the ROS 2 runs and the bag analysis all end here, so a metric is
computed one way whatever produced the samples.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import numpy as np

# Claim thresholds (README.md, "Claims"): stated once, used by every run and report.
CLAIM1_TIME_S = 10.0
CLAIM1_FRACTION = 0.02        # err_q over [9, 10) below 2 % of err_q(0)
CLAIM2_BALL_FACTOR = 1.0      # err_q over [10, 20) stays below err_q(0)
CLAIM3_WINDOW_S = 5.0
CLAIM3_FRACTION = 0.02        # err_q over the last 5 s below 2 % of err_q(0), as before the outage
CLAIM3_OBSERVER_TOL = 0.02    # err_rhat over the last 5 s [rad]
CLAIM4_SETTLE_FRACTION = 0.2  # convergence time: error stays below 20 % of its initial value
CLAIM5_FRACTION = 0.05        # RMS err_q over the last 5 s below 5 % of err_q(0), and above the sign law's


def stacked_errors(traj) -> dict[str, np.ndarray]:
    """||x(t) - x0(t)||_2 stacked over agents, shape (K,), for q, dq, r_hat, v_hat."""
    q0 = traj.q0[:, None, :]
    dq0 = traj.dq0[:, None, :]
    return {
        "err_q": np.sqrt(np.sum((traj.q - q0) ** 2, axis=(1, 2))),
        "err_dq": np.sqrt(np.sum((traj.dq - dq0) ** 2, axis=(1, 2))),
        "err_rhat": np.sqrt(np.sum((traj.r_hat - q0) ** 2, axis=(1, 2))),
        "err_vhat": np.sqrt(np.sum((traj.v_hat - dq0) ** 2, axis=(1, 2))),
    }


def per_second_max(t: np.ndarray, err: np.ndarray, duration_s: float) -> list[float]:
    """Entry k: max of err over the samples with t in [k, k+1), k = 0 .. ceil(duration) - 1."""
    seconds = int(math.ceil(duration_s - 1e-9))
    # The sample at t = k h is put in second floor(t) with a tolerance, so that 1000 * 0.001 is second 1.
    bins = np.floor(t + 1e-9).astype(int)
    out = []
    for s in range(seconds):
        sel = err[bins == s]
        out.append(float(np.max(sel)) if sel.size else float("nan"))
    return out


def _window(t, err, lo, hi):
    sel = (t >= lo - 1e-9) & (t < hi - 1e-9)
    return err[sel]


def _max(x: np.ndarray) -> float:
    """max, or NaN over an empty window (a run cut shorter than the window)."""
    return float(np.max(x)) if x.size else float("nan")


def settling_time(t: np.ndarray, err: np.ndarray, threshold: float) -> float:
    """First time [s] after which err stays below threshold to the end (inf if never)."""
    above = np.nonzero(err >= threshold)[0]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    return float(t[last + 1]) if last + 1 < t.size else math.inf


def outage_window(scenario) -> Optional[tuple[float, float]]:
    """The first G_B outage [s], if the scenario has one."""
    for o in scenario.topology.outages:
        if o.family == "estimate":
            return o.start_ns / 1e9, o.end_ns / 1e9
    return None


def summary(traj, scenario) -> dict:
    """Scalar measures used by the claims (and by claims 4 and 5 of other runs)."""
    errs = stacked_errors(traj)
    t = traj.t
    done = t < scenario.duration_s - 1e-9
    t, errs = t[done], {k: v[done] for k, v in errs.items()}
    end = scenario.duration_s
    out = {"err_q_initial": float(errs["err_q"][0])}
    outage = outage_window(scenario) or (CLAIM1_TIME_S, min(end, 2 * CLAIM1_TIME_S))
    out["err_q_before_outage"] = _max((_window(t, errs["err_q"], outage[0] - 1, outage[0])))
    out["err_q_outage_max"] = _max((_window(t, errs["err_q"], *outage)))
    tail = _window(t, errs["err_q"], end - CLAIM3_WINDOW_S, end)
    out["err_q_tail_max"] = _max(tail)
    out["err_q_tail_rms"] = float(np.sqrt(np.mean(tail ** 2))) if tail.size else float("nan")
    out["err_rhat_tail_max"] = _max((_window(t, errs["err_rhat"], end - CLAIM3_WINDOW_S, end)))
    before = t < outage[0]
    transient = (t >= 1.0) & before
    # How far velocities lag positions in synchrony: median of ||dq~|| / ||q~|| while converging.
    out["dq_to_q_error_ratio"] = (float(np.median(errs["err_dq"][transient] / errs["err_q"][transient]))
                                  if transient.any() else float("nan"))
    for key in ("err_q", "err_dq"):
        initial = float(errs[key][0])
        threshold = CLAIM4_SETTLE_FRACTION * initial if initial > 0 else 1e-6
        out[key.replace("err", "settle") + "_s"] = settling_time(t[before], errs[key][before], threshold)
    return out


def claims(traj, scenario, baseline: Optional[dict] = None) -> list[dict]:
    """The claims of the reference experiment (docs/experiment.md) measured on this run; 4 and 5 need the mu = 1.5 run's summary."""
    s = summary(traj, scenario)
    out = [
        {"id": 1, "text": "By t = 10 every follower has almost reached the leader.",
         "measured": s["err_q_before_outage"] / s["err_q_initial"],
         "pass": s["err_q_before_outage"] < CLAIM1_FRACTION * s["err_q_initial"]},
        {"id": 2, "text": "While G_B is empty the followers stay in a bounded ball around the leader.",
         "measured": s["err_q_outage_max"],
         "pass": bool(np.isfinite(s["err_q_outage_max"])
                      and s["err_q_outage_max"] < CLAIM2_BALL_FACTOR * s["err_q_initial"])},
        {"id": 3, "text": "Once G_B returns, the observers re-converge in finite time and tracking is exact again.",
         "measured": s["err_q_tail_max"] / s["err_q_initial"],
         "detail": {"err_q_tail_max": s["err_q_tail_max"], "err_rhat_tail_max": s["err_rhat_tail_max"]},
         "pass": s["err_q_tail_max"] < CLAIM3_FRACTION * s["err_q_initial"]
         and s["err_rhat_tail_max"] < CLAIM3_OBSERVER_TOL},
    ]
    if baseline is not None and scenario.controller.epsilon is None and scenario.controller.mu != baseline["mu"]:
        ratio = s["err_q_outage_max"] / baseline["err_q_outage_max"]
        vel_first = s["dq_to_q_error_ratio"]
        base_vel_first = baseline["dq_to_q_error_ratio"]
        slower = s["settle_q_s"] > baseline["settle_q_s"]
        out.append({"id": 4, "text": "With mu = 4: velocities synchronise fast relative to positions, overall "
                    "convergence is slower, and the ball during the outage is smaller.",
                    "measured": ratio,
                    "detail": {"outage_ball_ratio": ratio, "settle_q_s": s["settle_q_s"],
                               "baseline_settle_q_s": baseline["settle_q_s"],
                               "dq_to_q_error_ratio": vel_first,
                               "baseline_dq_to_q_error_ratio": base_vel_first},
                    "pass": bool(ratio < 1.0 and slower and vel_first < base_vel_first)})
    if scenario.controller.epsilon is not None:
        residual = s["err_q_tail_rms"]
        detail = {"tail_rms_err_q": residual}
        ok = residual < CLAIM5_FRACTION * s["err_q_initial"]
        if baseline is not None:
            detail["baseline_tail_rms_err_q"] = baseline["err_q_tail_rms"]
            ok = ok and residual > baseline["err_q_tail_rms"]
        out.append({"id": 5, "text": "With the continuous controller (epsilon = 0.5): practical tracking, "
                    "a small residual error.", "measured": residual, "detail": detail, "pass": bool(ok)})
    # A claim whose time window the run does not reach is not judged: pass is None, not False.
    end = scenario.duration_s
    outage = outage_window(scenario) or (CLAIM1_TIME_S, 2 * CLAIM1_TIME_S)
    needs = {1: outage[0], 2: outage[1], 3: outage[1] + CLAIM3_WINDOW_S, 4: outage[1], 5: outage[1]}
    for c in out:
        covered = end >= needs[c["id"]] - 1e-9
        c["covered"] = covered
        c["pass"] = bool(c["pass"]) if covered else None
        c["measured"] = float(c["measured"])
    return out


def metrics(traj, scenario, mode: str, baseline: Optional[dict] = None) -> dict:
    """The metrics.json document of a run (format of README.md, 'metrics.json')."""
    errs = stacked_errors(traj)
    per_second = {f"{k}_max": per_second_max(traj.t, v, scenario.duration_s) for k, v in errs.items()}
    s = summary(traj, scenario)
    return {"scenario": scenario.name, "mode": mode, "duration_s": scenario.duration_s,
            "per_second": per_second, "claims": claims(traj, scenario, baseline),
            "summary": dict(s, mu=scenario.controller.mu)}


def write_metrics(doc: dict, out: Path) -> None:
    """Write ``doc`` as ``out``/metrics.json (``out`` is created)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n")
