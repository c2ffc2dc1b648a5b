"""``scripts/el bench plants``: the plant engines of a URDF agent, per agent step, as ratios in
one invocation (docs/models.md, "Engines" and "The control period")."""
from __future__ import annotations

from el_bringup.benchmarks.runs import at_paper_step, step_cpu_us
from el_bringup.project import locate
from el_core import native
from el_experiment.scenario import parse_scenario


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
    return 0
