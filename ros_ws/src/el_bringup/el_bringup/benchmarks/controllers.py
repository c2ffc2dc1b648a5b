"""``scripts/el bench controllers``: each registered control law's cost per agent step, against
the paper's sign law, in one invocation (el_core.control_laws)."""
from __future__ import annotations

from el_bringup.benchmarks.runs import step_cpu_us
from el_bringup.project import locate
from el_core.control_laws import PAPER_LAWS, registered
from el_experiment.overrides import load_scenario_with

STEPS = 400


def _sets(name: str) -> list[str]:
    if name == "sign":
        return []
    if name == "continuous":
        return ["controller.epsilon=0.01"]
    return [f"controller={{type: {name}}}"]


def bench_controllers(duration: float | None = None, count: int = STEPS) -> int:
    """One step (1 ms, ten 0.1 ms physics steps) of agent 3 of the paper's arms as URDF under
    every registered law, CPU p50; the paper's run compiled (el_core.native), the others on the
    generic loop."""
    source = locate().scenarios / "robots" / "paper_urdf.yaml"
    costs = {}
    for name in sorted(registered(), key=lambda n: (n not in PAPER_LAWS, n)):
        costs[name] = step_cpu_us(load_scenario_with(source, _sets(name)), 3, count)
    base = costs["sign"]
    for name, us in costs.items():
        print(f"controllers {name:<16} {us:8.1f} us per agent step: {us / base:6.2f} x the sign law's")
    return 0
