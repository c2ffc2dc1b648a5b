"""Robots a registry package ships, by name: the URDFs of ``example-robot-data`` (no ROS).

A scenario's ``model: {robot: NAME}`` is the file and the joints to lock listed here; the package
is found through its installed metadata, so nothing depends on where pip put it.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from el_core.models.base import ModelError

PACKAGE = "example-robot-data"
"""The distribution that ships the URDFs."""


@dataclass(frozen=True)
class Robot:
    """A shipped robot: its URDF relative to the package's robots folder, the joints held at
    zero (a hand's fingers: not part of the arm), and a line for ``scripts/el`` to show."""

    urdf: str
    locked_joints: tuple[str, ...]
    about: str


ROBOT_ARMATURE = 0.1
"""[kg m^2] per joint: the geared motors' reflected rotor inertia, which these URDFs leave out and
a real arm has (MuJoCo Menagerie's UR5e uses this value). Without it a UR wrist's smallest
inertia is 5e-4 kg m^2 and the sign law's chattering and stiffness follow from that, not from
the robot; a scenario's ``armature`` overrides it."""


ROBOTS: dict[str, Robot] = {
    "ur3": Robot("ur_description/urdf/ur3_robot.urdf", (), "Universal Robots UR3, 6 joints"),
    "ur5": Robot("ur_description/urdf/ur5_robot.urdf", (), "Universal Robots UR5, 6 joints"),
    "ur10": Robot("ur_description/urdf/ur10_robot.urdf", (), "Universal Robots UR10, 6 joints"),
    "panda": Robot("panda_description/urdf/panda.urdf", ("panda_finger_joint1", "panda_finger_joint2"),
                   "Franka Emika Panda, 7 joints (fingers locked)"),
    "xarm7": Robot("xarm_description/urdf/xarm7.urdf", (), "UFACTORY xArm7, 7 joints"),
    "z1": Robot("z1_description/urdf/z1.urdf", ("jointGripper",), "Unitree Z1, 6 joints (gripper locked)"),
}


def robots_folder() -> Path:
    """Where the package's URDFs are installed; ModelError if it is not."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:
        raise ModelError(f"robot models need the {PACKAGE!r} package (requirements.txt installs it)") from exc
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def robot(name: str) -> tuple[Path, tuple[str, ...]]:
    """The URDF path and locked joints of a shipped robot; ModelError naming the known ones."""
    entry = ROBOTS.get(name)
    if entry is None:
        raise ModelError(f"unknown robot {name!r}; known: {', '.join(sorted(ROBOTS))}")
    return robots_folder() / entry.urdf, entry.locked_joints
