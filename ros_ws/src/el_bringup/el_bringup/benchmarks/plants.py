"""``scripts/el bench plants``: the plant engines of a URDF agent, per agent step, as ratios in
one invocation (docs/models.md, "Engines" and "The control period")."""
from __future__ import annotations

import tempfile
from pathlib import Path

from el_bringup.benchmarks.common import geomean, variant_runs
from el_bringup.benchmarks.runs import at_paper_step, step_cpu_us
from el_bringup.benchmarks.scale import realtime_row
from el_bringup.launcher import LaunchError, RunOptions, launch
from el_bringup.project import locate
from el_core import native
from el_experiment.overrides import load_scenario_with
from el_experiment.scenario import parse_scenario

PROCESS_REPEATS = 2
REALTIME_PLANT_RATES_HZ = (200, 500)
REALTIME_MU = 0.02
"""mu for the realtime runs: the damping a torque held over 5 ms (200 Hz) keeps stable on the
paper's light arms (docs/models.md, "Where the plant runs")."""


def bench_plants(duration: float | None = None, count: int = 1000) -> int:
    """One step of a UR5 of robots/ur_team (1 ms period, 0.1 ms physics step) on each engine,
    with the torque fresh at every physics step and held over a 1 ms control period; the model
    engine compiled and on its Python loop."""
    base = at_paper_step(locate().scenarios / "robots" / "ur_team.yaml", duration or 1.0)
    cases = {}
    for engine in ("model", "mujoco"):
        for held in (False, True):
            raw = dict(base.raw, plant={"engine": engine}, **({"control_period_s": 0.001} if held else {}))
            sc = parse_scenario(raw, base.source, base.name)
            cases[engine, held] = step_cpu_us(sc, 2, count)
            if engine == "model":
                with native.python_loop():
                    cases["python", held] = step_cpu_us(sc, 2, count)
    labels = {False: "torque fresh at every physics step", True: "torque held over a 1 ms control period"}
    for held, label in labels.items():
        m, j, py = cases["model", held], cases["mujoco", held], cases["python", held]
        print(f"plants     UR5 agent step, 10 physics steps, {label}, CPU p50: model engine {m:.1f} us (compiled), "
              f"{py:.1f} us (Python loop); MuJoCo {j:.1f} us: MuJoCo {py / j:.2f} x faster than the Python loop, "
              f"{m / j:.2f} x the compiled step's speed")
    return bench_plant_processes(duration or 3.0) or bench_plant_realtime(duration or 5.0)


def bench_plant_processes(duration: float) -> int:
    """A recorded lockstep run of the paper's arms as URDF with each plant in its agent and in a
    plant node of its own, the same control period (the communication period): the steady
    real-time factors, alternated PROCESS_REPEATS times."""
    rtf: dict[str, list[float]] = {"node": [], "separate": []}
    for _ in range(PROCESS_REPEATS):
        for process in rtf:
            sc = load_scenario_with(locate().scenarios / "robots" / "paper_urdf.yaml",
                                    [f"plant.process={process}", "control_period_s=0.001"]).with_duration(duration)
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    res = launch(sc, Path(tmp), RunOptions(quiet=True, stall_timeout_s=600))
                except LaunchError as exc:
                    print(f"plants     {process} plants: failed: {str(exc).splitlines()[0]}")
                    return 1
            rtf[process].append(res.steady_real_time_factor or float("nan"))
    node, separate = geomean(rtf["node"]), geomean(rtf["separate"])
    print(f"plants     paper arms as URDF, lockstep, recorded, {duration:g} s: steady real-time factor in-node "
          f"{node:.3f}, separate plant nodes {separate:.3f}: {separate / node:.2f} of in-node's "
          f"(runs: {', '.join(f'{x:.3f}' for x in rtf['node'])} / {', '.join(f'{x:.3f}' for x in rtf['separate'])})")
    return 0


def bench_plant_realtime(duration: float, rates=REALTIME_PLANT_RATES_HZ) -> int:
    """Realtime runs of the paper's arms as URDF on MuJoCo, each commanded once per period, with
    the plants in the agents and in plant nodes of their own (10 processes against 5): the share
    of ticks and the p99 lateness of the worst agent at each rate (``bench realtime``'s rule)."""
    held: dict[str, list[int]] = {"node": [], "separate": []}
    for rate in rates:
        for process in held:
            sc = load_scenario_with(locate().scenarios / "robots" / "paper_urdf.yaml", [
                f"plant.process={process}", "plant.engine=mujoco", f"communication_period_s={1.0 / rate!r}",
                f"control_period_s={1.0 / rate!r}", f"controller.mu={REALTIME_MU}"]).with_duration(duration)
            runs = variant_runs("plants", sc, [(process, RunOptions(mode="realtime", quiet=True))])
            if process not in runs:
                continue
            row = realtime_row(rate, {n: d for n, d in runs[process][1].items() if n.startswith("agent_")})
            if row["held"]:
                held[process].append(rate)
            verdict = "held" if row["held"] else "not held"
            print(f"plants     realtime {rate:>4} Hz, MuJoCo, {process} plants: worst agent ran "
                  f"{100 * row['ticks']:.1f} % of its ticks, p99 lateness {row['p99_ms']:.2f} ms: {verdict}")
    for process, rates_held in held.items():
        print(f"plants     realtime highest rate held with {process} plants: "
              f"{max(rates_held) if rates_held else 'none'} Hz (aim 500 Hz)")
    return 0
