"""What every command's arguments share: argument types that give one line for a bad value,
the parser that prints that line, the scenario argument and the run's domain.
"""
from __future__ import annotations

import argparse
import math
import os
import secrets
from collections.abc import Callable, Sequence
from typing import Any

from el_bringup.project import Project
from el_bringup.supervision.processes import MAX_DOMAIN_ID
from el_experiment.deployment import MAX_HOSTS
from el_experiment.overrides import load_scenario_with
from el_experiment.scenario import Scenario

SET_HELP = ("change a scenario field before the run, PATH=VALUE: a dotted path (controller.beta, "
            "agents[2].model.payload.mass_kg, plant.engine) and a YAML value (repeatable)")


def load(project: Project, arg: str, duration: float | None = None, sets: Sequence[str] = ()) -> Scenario:
    """The scenario ``arg`` names, with ``--set`` applied and cut to ``duration``."""
    sc = load_scenario_with(project.scenario_path(arg), sets)
    return sc.with_duration(duration) if duration is not None else sc


def ranged(kind: type, what: str, low: float, high: float, expected: str, low_open: bool = False
            ) -> Callable[[str], Any]:
    """An argparse type: a finite ``kind`` (int or float) in [low, high], or (low, high]; a value
    that is not ``what`` or not ``expected`` is one line from argparse."""
    def convert(text: str):
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not (math.isfinite(x) and (low < x if low_open else low <= x) and x <= high):
            raise argparse.ArgumentTypeError(f"must be {expected}, got {text!r}")
        return x
    return convert


# --duration: the scenario then checks the grid; --domain-id: a ROS_DOMAIN_ID this project may use.
duration_type = ranged(float, "a number of seconds", 0.0, math.inf, "a positive, finite number of seconds",
                    low_open=True)


host_count_type = ranged(int, "a number of hosts", 1, MAX_HOSTS - 1, f"in 1..{MAX_HOSTS - 1}")


domain_id_type = ranged(int, "an integer", 0, MAX_DOMAIN_ID, f"in 0..{MAX_DOMAIN_ID}")


port_type = ranged(int, "a TCP port", 1, 65535, "in 1..65535")


minutes_type = ranged(float, "a number of minutes", 0.0, 24 * 60, "minutes in (0, 1440]", low_open=True)


interval_type = ranged(float, "a number of seconds", 0.5, 3600, "seconds in [0.5, 3600]")


settle_type = ranged(float, "a number of seconds", 0.0, 24 * 3600, "seconds in [0, 86400]")


bag_mib_type = ranged(float, "a size in MiB", 0.0, 2 ** 20, "0 (one file) or a size up to 1 TiB in MiB")


def numbers_type(text: str) -> list[float]:
    try:
        xs = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not xs or not all(math.isfinite(x) and x >= 0 for x in xs):
        raise argparse.ArgumentTypeError(f"must be non-negative finite numbers, got {text!r}")
    return xs


def host_port_type(text: str) -> str:
    """--discovery-server HOST:PORT."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    return text


class BadEnvironment(ValueError):
    """An environment variable the command reads holds a value it cannot use."""


def run_domain(given: int | None) -> int | None:
    """--domain-id, else ROS_DOMAIN_ID from the environment (as every ROS 2 tool takes it), else
    None: a free domain. A malformed ROS_DOMAIN_ID is one line and exit 2, as a bad argument."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if given is not None or not text:
        return given
    try:
        return domain_id_type(text)
    except argparse.ArgumentTypeError as exc:
        raise BadEnvironment(f"ROS_DOMAIN_ID={text!r} in the environment: {exc}") from None


def run_file_domain(given: int | None) -> int:
    """A run file's domain: --domain-id, else ROS_DOMAIN_ID, else one drawn at random (every
    machine of the run takes it from the file, so no machine's lock can choose it)."""
    domain = run_domain(given)
    return domain if domain is not None else secrets.randbelow(MAX_DOMAIN_ID) + 1


class Parser(argparse.ArgumentParser):
    """Bad arguments get one line, naming the argument (not the whole usage)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


OPEN_CONTROL_HELP = ("open the run's control to its whole domain: the nodes take gain changes and topology "
                     "requests unsealed, from anyone there (ros2 param set, ros2 service call); without it only "
                     "'scripts/el ctl', which seals them with the run's key")


def scheduler_type(text: str) -> str:
    """An argparse type: a Dask scheduler's address, tcp://HOST:PORT."""
    host, _, port = text.removeprefix("tcp://").rpartition(":")
    if not text.startswith("tcp://") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not tcp://HOST:PORT")
    return text
