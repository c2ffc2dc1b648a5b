"""metrics.json: per-second error maxima and the five claims of the reference experiment, from sampled series.

Pure numpy; the reference run, the ROS 2 runs and the bag analysis all end here, so a metric is
computed one way whatever produced the samples.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from el_experiment.gains import analyse_scenario
from el_experiment.run_dir import RunDir
from el_experiment.theory_bounds import observer_time_estimate, omega_radius, outage_ball_bound

# Claim thresholds (docs/analysis.md, "Claims and their thresholds"): stated once, used by every
# run and report. Each is set so that the paper's controller passes with a margin and an ablated
# one fails (docs/analysis.md says which variant each claim catches; tests/test_reference_claims.py
# runs them).
CLAIM1_TIME_S = 10.0
CLAIM1_FRACTION = 0.02        # err_q over [9, 10) below 2 % of err_q(0)
CLAIM3_WINDOW_S = 5.0
CLAIM3_FRACTION = 0.02        # err_q over the last 5 s below 2 % of err_q(0), as before the outage
OBSERVER_TOL_FACTOR = 2.0     # observer tolerance: this times the sampled observer's own band
CLAIM4_SETTLE_FRACTION = 0.2  # convergence time: error stays below 20 % of its initial value
CLAIM4_BALL_RATIO = 0.95      # mu = 4: outage ball at most 95 % of the mu = 1.5 run's
CLAIM4_SLOWER = 1.5           # mu = 4: settles at least 1.5 times later than the mu = 1.5 run
CLAIM4_VELOCITY_FIRST = 0.5   # mu = 4: median ||dq~|| / ||q~|| at most half the mu = 1.5 run's
CLAIM5_FRACTION = 0.05        # RMS err_q over the last 5 s below 5 % of err_q(0), and above the sign law's


def estimate_depths(scenario) -> list[int]:
    """Per agent (scenario order): the largest number of G_B hops from the leader over the
    estimate graphs G_B,j (n where the agent cannot be reached in some G_B,j)."""
    n = len(scenario.agents)
    depths = []
    for a in scenario.agents:
        d = 0
        for g in scenario.topology.estimate:
            graph = nx.DiGraph([(e.source, e.target) for e in g.edges])
            try:
                d = max(d, nx.shortest_path_length(graph, 0, a.agent_id))
            except (nx.NetworkXNoPath, nx.NodeNotFound):
                d = n
        depths.append(d)
    return depths


def observer_tolerances(scenario) -> tuple[np.ndarray, np.ndarray]:
    """Per agent, how close the sampled observer of eq. (14) comes to the leader once converged:
    (tol_r [rad], tol_v [rad/s]), shape (n,) each.

    An agent d G_B hops from the leader sees the leader's state d periods late, and its own sign
    terms move r_hat by omega1 h and v_hat by omega2 h per step, so its converged error is about
    ``(d a0 + omega2) h`` for v_hat and ``(d v0 + omega1) h`` for r_hat, with v0, a0 the largest
    ||dq0||, ||ddq0|| of the run (measured on paper.yaml: 0.0130-0.0236 rad/s against
    0.0162-0.0236 from the formula). The tolerance is OBSERVER_TOL_FACTOR times that.
    """
    v0, a0 = scenario.leader.bounds(1, scenario.duration_s, step=0.01)
    h = scenario.period_s
    d = np.asarray(estimate_depths(scenario), dtype=float)
    o = scenario.observer
    return (OBSERVER_TOL_FACTOR * (d * v0 + o.omega1) * h, OBSERVER_TOL_FACTOR * (d * a0 + o.omega2) * h)


def observer_converged_since(t: np.ndarray, e_r: np.ndarray, e_v: np.ndarray, tol_r: float, tol_v: float,
                             start: float = 0.0, until: float | None = None) -> float:
    """First time >= start after which ||r_hat - q0|| <= tol_r and ||v_hat - dq0|| <= tol_v hold
    up to ``until`` (the end when None); inf if they never hold from some time on."""
    sel = (t >= start - 1e-9) & ((t < until - 1e-9) if until is not None else True)
    t, ok = t[sel], (e_r[sel] <= tol_r) & (e_v[sel] <= tol_v)
    if t.size == 0:
        return math.nan
    bad = np.nonzero(~ok)[0]
    if bad.size == 0:
        return float(t[0])
    return float(t[bad[-1] + 1]) if bad[-1] + 1 < t.size else math.inf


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
    seconds = math.ceil(duration_s - 1e-9)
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


def _of_initial(err: float, s: dict) -> float:
    """``err`` as a fraction of the initial error; a run started on the leader has none to take a
    fraction of: its fraction is 0 where it stays there, else infinite."""
    if s["err_q_initial"] > 0:
        return err / s["err_q_initial"]
    return 0.0 if err == 0 else math.inf


def outage_window(scenario) -> tuple[float, float] | None:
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
    out: dict[str, Any] = {"err_q_initial": float(errs["err_q"][0])}
    # Without an outage, the window where one would be; a run shorter than that has none at its end.
    outage = outage_window(scenario) or (min(CLAIM1_TIME_S, end), min(end, 2 * CLAIM1_TIME_S))
    out["err_q_before_outage"] = _max(_window(t, errs["err_q"], outage[0] - 1, outage[0]))
    out["err_q_outage_max"] = _max(_window(t, errs["err_q"], *outage))
    tail = _window(t, errs["err_q"], end - CLAIM3_WINDOW_S, end)
    out["err_q_tail_max"] = _max(tail)
    out["err_q_tail_rms"] = float(np.sqrt(np.mean(tail ** 2))) if tail.size else float("nan")
    out["err_rhat_tail_max"] = _max(_window(t, errs["err_rhat"], end - CLAIM3_WINDOW_S, end))
    out["err_vhat_tail_max"] = _max(_window(t, errs["err_vhat"], end - CLAIM3_WINDOW_S, end))
    tol_r, tol_v = observer_tolerances(scenario)
    # The stacked tolerance of the stacked error: sqrt(sum_i tol_i^2).
    out["observer_tol_r"], out["observer_tol_v"] = float(np.linalg.norm(tol_r)), float(np.linalg.norm(tol_v))
    valid = traj.t < scenario.duration_s - 1e-9
    reconv: list[float] = []
    for c in range(len(scenario.agents)):
        e_r = np.linalg.norm(traj.r_hat[valid, c] - traj.q0[valid], axis=1)
        e_v = np.linalg.norm(traj.v_hat[valid, c] - traj.dq0[valid], axis=1)
        reconv.append(observer_converged_since(traj.t[valid], e_r, e_v, tol_r[c], tol_v[c], start=outage[1])
                      - outage[1])
    out["observer_reconvergence_s"] = reconv
    out.update(_against_theory(scenario, traj, t, errs, outage, end))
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


def _against_theory(scenario, traj, t: np.ndarray, errs: dict, outage: tuple[float, float], end: float) -> dict:
    """The summary's numbers claims 2 and 3 compare with the theory (el_experiment.theory_bounds):
    the outage ball bound, when the tracking error enters claim 3's tolerance after the outage and
    stays in it, and the observers' hop-by-hop re-convergence time from their errors as G_B returns."""
    initial = float(errs["err_q"][0])
    after = t >= outage[1] - 1e-9
    settle = settling_time(t[after], errs["err_q"][after], CLAIM3_FRACTION * initial) if after.any() else math.inf
    first = int(np.argmax(traj.t >= outage[1] - 1e-9)) if (traj.t >= outage[1] - 1e-9).any() else None
    if first is None or np.isnan(traj.v_hat[first]).any():
        t1 = math.nan
    else:
        e_v = float(np.max(np.abs(traj.v_hat[first] - traj.dq0[first])))
        e_r = float(np.max(np.abs(traj.r_hat[first] - traj.q0[first])))
        t1 = observer_time_estimate(scenario, e_v, e_r, max(estimate_depths(scenario)), outage)
    return {"outage_ball_bound": outage_ball_bound(scenario, outage),
            "tracking_reconvergence_s": settle - outage[1],
            "reconvergence_deadline_s": end - CLAIM3_WINDOW_S - outage[1],
            "observer_t1_estimate_s": t1}


def claims(traj, scenario, baseline: dict | None = None, s: dict | None = None) -> list[dict]:
    """The claims of the reference experiment (docs/experiment.md) measured on this run; 4 and 5
    need the mu = 1.5 run's summary. ``claimed`` says whether the scenario expects the claim;
    ``pass`` is the measurement's verdict either way. ``s``: this run's :func:`summary`, when
    the caller has it already."""
    s = summary(traj, scenario) if s is None else s
    out = [
        {"id": 1, "text": "By t = 10 every follower has almost reached the leader.",
         "measured": _of_initial(s["err_q_before_outage"], s), "threshold": CLAIM1_FRACTION,
         "pass": s["err_q_before_outage"] < CLAIM1_FRACTION * s["err_q_initial"]},
        {"id": 2, "text": "While G_B is empty the followers stay in a bounded ball around the leader.",
         "measured": s["err_q_outage_max"], "threshold": s["outage_ball_bound"],
         "detail": {"threshold": s["outage_ball_bound"],
                    "basis": "the consensus term's settled deflection under the outage's worst load "
                             "(el_experiment.theory_bounds.outage_ball_bound)"},
         # No finite bound (eta = 0, a G_A,j without a spanning tree): nothing is shown to hold them.
         "pass": bool(np.isfinite(s["outage_ball_bound"]) and s["err_q_outage_max"] < s["outage_ball_bound"])},
        _claim3(s),
    ]
    if baseline is not None and scenario.controller.epsilon is None and scenario.controller.mu != baseline["mu"]:
        ratio = s["err_q_outage_max"] / baseline["err_q_outage_max"]
        vel_first = s["dq_to_q_error_ratio"]
        base_vel_first = baseline["dq_to_q_error_ratio"]
        slower = s["settle_q_s"] >= CLAIM4_SLOWER * baseline["settle_q_s"]
        out.append({"id": 4, "text": "With mu = 4: velocities synchronise fast relative to positions, overall "
                    "convergence is slower, and the ball during the outage is smaller.",
                    "measured": ratio, "threshold": CLAIM4_BALL_RATIO,
                    "detail": {"outage_ball_ratio": ratio, "settle_q_s": s["settle_q_s"],
                               "baseline_settle_q_s": baseline["settle_q_s"],
                               "settle_dq_s": s["settle_dq_s"], "baseline_settle_dq_s": baseline.get("settle_dq_s"),
                               "dq_to_q_error_ratio": vel_first,
                               "baseline_dq_to_q_error_ratio": base_vel_first},
                    "pass": bool(ratio <= CLAIM4_BALL_RATIO and slower
                                 and vel_first <= CLAIM4_VELOCITY_FIRST * base_vel_first)})
    if scenario.controller.epsilon is not None:
        residual = s["err_q_tail_rms"]
        detail = {"tail_rms_err_q": residual, **_omega(scenario)}
        ok = residual < CLAIM5_FRACTION * s["err_q_initial"]
        if baseline is not None:
            detail["baseline_tail_rms_err_q"] = baseline["err_q_tail_rms"]
            ok = ok and residual > baseline["err_q_tail_rms"]
        out.append({"id": 5, "text": "With the continuous controller (epsilon = 0.5): practical tracking, "
                    "a small residual error.", "measured": residual, "threshold": CLAIM5_FRACTION * s["err_q_initial"],
                    "detail": detail, "pass": bool(ok)})
    # A claim whose time window the run does not cover is not judged: pass is None, not False.
    # The tail of claims 3 and 5 is the last CLAIM3_WINDOW_S of the scenario as its file defines
    # it: a run cut before that end has not seen the re-convergence the claim is about.
    # A recording that stops early (a killed run) covers only as far as its samples go.
    end = min(scenario.duration_s, _samples_until(traj))
    outage = outage_window(scenario) or (CLAIM1_TIME_S, 2 * CLAIM1_TIME_S)
    tail = max(outage[1] + CLAIM3_WINDOW_S, scenario.defined_duration_s)
    needs = {1: outage[0], 2: outage[1], 3: tail, 4: outage[1], 5: tail}
    for c in out:
        covered = end >= needs[c["id"]] - 1e-9
        c["covered"] = covered
        c["claimed"] = c["id"] in scenario.expect_claims
        c["pass"] = bool(c["pass"]) if covered else None
        c["measured"] = float(c["measured"])
        # How far the measurement is inside its threshold (negative: outside), in its own unit.
        c["margin"] = float(c["threshold"] - c["measured"]) if math.isfinite(c["threshold"]) else math.nan
    return out


def _claim3(s: dict) -> dict:
    """Claim 3: after the outage the tracking error enters its tolerance (2 % of err_q(0)) and
    stays in it from then on, for at least the last 5 s; every observer re-converges, and its
    error at the end is within the sampled observer's tolerance."""
    tol = CLAIM3_FRACTION * s["err_q_initial"]
    stays = s["tracking_reconvergence_s"] <= s["reconvergence_deadline_s"]
    return {"id": 3, "text": "Once G_B returns, the observers re-converge in finite time and tracking is exact again.",
            "measured": _of_initial(s["err_q_tail_max"], s), "threshold": CLAIM3_FRACTION,
            "detail": {"err_q_tail_max": s["err_q_tail_max"], "tolerance": tol,
                       "tracking_reconvergence_s": s["tracking_reconvergence_s"],
                       "err_rhat_tail_max": s["err_rhat_tail_max"], "err_vhat_tail_max": s["err_vhat_tail_max"],
                       "observer_tol_r": s["observer_tol_r"], "observer_tol_v": s["observer_tol_v"],
                       "observer_reconvergence_s": s["observer_reconvergence_s"],
                       "observer_t1_estimate_s": s["observer_t1_estimate_s"]},
            "pass": bool(stays and s["err_q_tail_max"] < tol
                         and s["err_rhat_tail_max"] <= s["observer_tol_r"]
                         and s["err_vhat_tail_max"] <= s["observer_tol_v"]
                         and all(math.isfinite(x) for x in s["observer_reconvergence_s"]))}


_OMEGA_INPUTS: dict = {}
"""The gain analysis' decay rate, lambda_min(N_mu) and gamma_min per scenario and gains: the
analysis takes seconds, and one process may judge many runs of one scenario."""


def _omega(scenario) -> dict:
    """The continuous law's residual ball Omega from the gain analysis (worst graph): its radius
    and the decay rate it needs; an infinite radius when the gains give no positive rate."""
    key = (scenario.source, scenario.name, scenario.controller, scenario.observer, scenario.duration_ns)
    if key not in _OMEGA_INPUTS:
        an, _ = analyse_scenario(scenario)
        _OMEGA_INPUTS[key] = (min(pg["Lambda"] for pg in an.per_graph), min(pg["c"] for pg in an.per_graph),
                              min(g.gamma_min for g in an.graphs))
    rate, c_min, gamma = _OMEGA_INPUTS[key]
    radius = omega_radius(scenario, rate, c_min, gamma)
    return {"omega_radius": radius, "omega_decay_rate": rate,
            "omega_basis": "Omega of eq:claw_track_sig with psi = min_j Lambda_j"
                           + ("" if math.isfinite(radius) else ": the gains give no positive decay rate, so the "
                                                                  "theory bounds no residual")}


def _samples_until(traj) -> float:
    """The time of the last sample at which every agent's q is known [s] (-inf: none is)."""
    known = np.nonzero(np.all(np.isfinite(traj.q), axis=(1, 2)))[0]
    return float(traj.t[known[-1]]) if known.size else -math.inf


def expected_claims_failed(doc: dict) -> list[int]:
    """The claims a metrics document's scenario expects that its run covered and failed."""
    return [c["id"] for c in doc["claims"] if c.get("claimed", True) and c["pass"] is False]


def metrics(traj, scenario, mode: str, baseline: dict | None = None) -> dict:
    """The metrics.json document of a run (format of docs/analysis.md, 'metrics.json')."""
    errs = stacked_errors(traj)
    per_second = {f"{k}_max": per_second_max(traj.t, v, scenario.duration_s) for k, v in errs.items()}
    s = summary(traj, scenario)
    return {"scenario": scenario.name, "mode": mode, "duration_s": scenario.duration_s,
            "per_second": per_second, "claims": claims(traj, scenario, baseline, s),
            "summary": dict(s, mu=scenario.controller.mu), "actuation": actuation(traj, scenario)}


def _velocity_limits(model) -> tuple[float, ...] | None:
    limits = getattr(model, "velocity_limits", None)
    return limits() if limits is not None else None


def _effort_ratings(model) -> tuple[float, ...] | None:
    try:
        return model.effort_limits() if hasattr(model, "effort_limits") else None
    except ValueError:   # a URDF joint without a positive <limit effort>: no rating to compare with
        return None


def actuation(traj, scenario) -> dict:
    """Per agent and joint: the effort limit [N m] (None: none), the share of communication
    periods in which the joint saturated (its commanded mean torque over the period differs from
    the applied one: the actuator clipped it at some physics step), the peak |commanded| and
    |applied| mean torques [N m], where the model rates its joints' effort (a URDF's <limit
    effort>) that rating and the peak |commanded| over it (``peak_over_rating``, the largest of
    the joints), and where it rates their velocity the peak |dq| [rad/s] against that rating and
    the joints above it."""
    out = {}
    valid = np.all(np.isfinite(traj.effort[1:]), axis=2)   # effort k is over [t_(k-1), t_k)
    for c, a in enumerate(scenario.agents):
        rows = valid[:, c]
        applied, commanded = traj.effort[1:][rows, c], traj.commanded[1:][rows, c]
        saturated = ~np.isclose(commanded, applied, rtol=1e-12, atol=0.0)
        doc = {"effort_limit": list(a.effort_limit) if a.effort_limit is not None else None,
               "saturated_share": [float(x) for x in saturated.mean(axis=0)] if rows.any() else None,
               "peak_commanded": [float(x) for x in np.abs(commanded).max(axis=0)] if rows.any() else None,
               "peak_applied": [float(x) for x in np.abs(applied).max(axis=0)] if rows.any() else None}
        rating = _effort_ratings(a.model)
        if rating is not None and doc["peak_commanded"] is not None:
            doc.update(effort_rating=list(rating), peak_over_rating=max(
                p / r for p, r in zip(doc["peak_commanded"], rating)))
        vmax = _velocity_limits(a.model)
        if vmax is not None:
            dq = np.abs(traj.dq[:, c])
            peak = np.nanmax(dq, axis=0) if np.isfinite(dq).any() else np.full(len(vmax), np.nan)
            doc.update(velocity_limit=list(vmax), peak_velocity=[float(x) for x in peak],
                       velocity_exceeded=[name for name, v, lim in zip(a.model.joint_names, peak, vmax) if v > lim])
        out[f"agent_{a.agent_id}"] = doc
    return out


def strict_json(x):
    """``x`` with every NaN or infinite float replaced by null, for readers that refuse the
    Infinity token (jq, JavaScript, most JSON libraries). In a mapping, ``<key>_null`` beside a
    nulled ``<key>`` says why: "infinite" (never settles, never converges) or "undefined" (the run
    does not reach the window)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out[k] = strict_json(v)
            if isinstance(v, float) and not math.isfinite(v):
                out[f"{k}_null"] = "infinite" if math.isinf(v) else "undefined"
            elif isinstance(v, (list, tuple)) and any(isinstance(e, float) and not math.isfinite(e) for e in v):
                out[f"{k}_null"] = "entries that are null are infinite (never reached) or undefined"
        return out
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    return x


def from_strict(doc: dict) -> dict:
    """The inverse of :func:`strict_json` for one flat mapping: null with its ``_null`` reason
    back to inf or NaN."""
    out = {}
    for k, v in doc.items():
        if k.endswith("_null") and k[:-5] in doc:
            continue
        reason = doc.get(f"{k}_null")
        if v is None and reason is not None:
            v = math.inf if reason == "infinite" else math.nan
        out[k] = v
    return out


def dumps(doc: dict) -> str:
    """``doc`` as strict JSON (:func:`strict_json`), indented."""
    return json.dumps(strict_json(doc), indent=2, allow_nan=False) + "\n"


def write_metrics(doc: dict, out: Path) -> None:
    """Write ``doc`` as ``out``/metrics.json, strict JSON (``out`` is created)."""
    run = RunDir(out)
    run.root.mkdir(parents=True, exist_ok=True)
    run.metrics.write_text(dumps(doc))
