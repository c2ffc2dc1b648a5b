"""The ranges of every number a scenario or a node parameter can hold: one table, used both by
the scenario loader (el_experiment.scenario) and by the nodes' parameter descriptors, so that a
scenario ``scripts/el check`` accepts is one every node accepts and survives.

Free of ROS and of numpy. Bounds are inclusive unless ``low_open``. Why each bound is what it is:

- gains, arm parameters: finite and positive; above 1e4 (gains) or 1e3 (kg, m, kg m^2) no
  two-link arm or controller of this experiment makes sense and the stiff closed loop would need
  a physics step below the smallest allowed one;
- the communication period h: 10 us .. 1 s; the physics step: 100 ns .. h;
- initial angles and velocities: |x| <= 1e3 rad, rad/s (far larger values overflow cos and sin
  arguments into a math domain error in the first step);
- run length: at most MAX_SAMPLES samples of all agents together (steps x agents), so that the
  sampled series every run keeps in memory (5 arrays of 2 floats per sample, plus the agents'
  own records) stay below about 1 GB;
- agents: at most MAX_AGENTS. Each follower is its own OS process with rclpy and Fast DDS, about
  86 MB resident (measured with paper.yaml, shared libraries counted), so 200 agents take at most
  about 17 GB of the 24 GB machine
  the project is built on; the dense n x n matrices of the gain analysis are then 0.3 MB.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

NS_PER_S = 1_000_000_000
"""Nanoseconds per second: every time of a run is an integer number of nanoseconds."""

MAX_AGENTS = 200
MAX_SAMPLES = 10_000_000
MAX_SUBSTEPS = 10_000
MAX_SCENARIO_BYTES = 1_000_000


@dataclass(frozen=True)
class Range:
    """A closed (or left-open) interval with its unit and meaning."""

    low: float
    high: float
    unit: str
    text: str
    low_open: bool = False

    def reason(self, value: float) -> str | None:
        """Why ``value`` is outside the range (None when it is inside)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be a number, got {value!r}"
        if not math.isfinite(value):
            return f"must be finite, got {value!r}"
        if value < self.low or (self.low_open and value == self.low) or value > self.high:
            left = "(" if self.low_open else "["
            return f"must be in {left}{self.low:g}, {self.high:g}]{' ' + self.unit if self.unit else ''}, got {value!r}"
        return None

    def vector_reason(self, values: Iterable[float]) -> str | None:
        for k, v in enumerate(values):
            why = self.reason(v)
            if why is not None:
                return f"entry {k} {why}"
        return None


def _pos(high: float, unit: str, text: str) -> Range:
    return Range(0.0, high, unit, text, low_open=True)


RANGES: dict[str, Range] = {
    "communication_period_s": Range(1e-5, 1.0, "s", "Sample, send and observer period h"),
    "physics_step_s": Range(1e-7, 1.0, "s", "Physics step of each arm (divides h)"),
    "duration_s": _pos(1e7, "s", "Run length"),
    "gravity": Range(0.0, 100.0, "m/s^2", "Gravitational acceleration"),
    "mu": _pos(1e4, "s", "Controller gain mu"),
    # eta, beta, omega1, omega2 may be 0: not the paper's algorithm, but the ablation variants
    # (no consensus term, no robust term, an observer deaf to G_B) that the claims must reject.
    "eta": Range(0.0, 1e4, "", "Controller gain eta"),
    "beta": Range(0.0, 1e4, "N m", "Controller gain beta"),
    "epsilon": _pos(1e4, "", "Continuous-law epsilon"),
    "omega1": Range(0.0, 1e4, "rad/s", "Observer gain omega1"),
    "omega2": Range(0.0, 1e4, "rad/s^2", "Observer gain omega2"),
    "arm": _pos(1e3, "kg, m, kg m^2", "Arm parameter (Table I units)"),
    "q0": Range(-1e3, 1e3, "rad", "Initial joint angles"),
    "dq0": Range(-1e3, 1e3, "rad/s", "Initial joint velocities"),
    "r_hat0": Range(-1e3, 1e3, "rad", "Initial leader position estimate"),
    "v_hat0": Range(-1e3, 1e3, "rad/s", "Initial leader velocity estimate"),
    "disturbance.amplitude": Range(-1e3, 1e3, "N m", "Disturbance amplitude per joint"),
    "disturbance.frequency": Range(0.0, 1e4, "rad/s", "Disturbance frequency per joint"),
    "disturbance.phase": Range(-1e3, 1e3, "rad", "Disturbance phase per joint"),
    "leader.amplitude": Range(-1e3, 1e3, "rad", "Leader sinusoid amplitude"),
    "leader.frequency": Range(0.0, 1e4, "rad/s", "Leader sinusoid frequency"),
    "leader.phase": Range(-1e3, 1e3, "rad", "Leader sinusoid phase"),
    "leader.offset": Range(-1e3, 1e3, "rad", "Constant part of the leader's angles"),
    "edge_weight": _pos(1e4, "", "Edge weight a_ij or b_ij"),
    "switching.period_s": _pos(1e7, "s", "Switching period of sigma(t)"),
    "switching.start_s": Range(0.0, 1e7, "s", "Time of the first switch"),
    "outage_time_s": Range(0.0, 1e7, "s", "Start or end of an outage"),
}


def check(name: str, value: float) -> str | None:
    """The reason ``value`` is not allowed for parameter ``name`` (None when it is)."""
    return RANGES[name].reason(value)
