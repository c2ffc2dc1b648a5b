"""Where the project's files are: from a source tree or from an installed colcon workspace.

A source tree (a clone) is found from ``EL_ROOT`` or from the working directory (it, or its
nearest ancestor, holds ``scenarios/`` and ``ros_ws/src/el_bringup/``). An installed workspace
(``colcon build``, then ``source install/setup.bash``) is found through the ament index, the
way ``ros2 launch`` finds a package's share directory: the scenarios and the Fast DDS profile
are installed under ``share/el_bringup/``. The source tree wins where both exist, so that a
developer's edits are what runs.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PACKAGE = "el_bringup"
PAPER_SCENARIOS = ("paper", "paper_mu4", "paper_eps")


def _is_source_tree(path: Path) -> bool:
    return (path / "scenarios").is_dir() and (path / "ros_ws" / "src" / PACKAGE).is_dir()


def find_source_tree(start: Path | None = None) -> Path | None:
    """The project's source tree: ``EL_ROOT`` if set, else ``start`` (default: the working
    directory) or its nearest ancestor that is one; None outside a source tree."""
    env = os.environ.get("EL_ROOT")
    if env:
        return Path(env).resolve()
    here = (start or Path.cwd()).resolve()
    for candidate in (here, *here.parents):
        if _is_source_tree(candidate):
            return candidate
    return None


def installed_share() -> Path | None:
    """``share/el_bringup`` of an installed workspace on AMENT_PREFIX_PATH, or None."""
    try:
        return Path(get_package_share_directory(PACKAGE, print_warning=False))
    except (PackageNotFoundError, OSError):
        # OSError (EnvironmentError): AMENT_PREFIX_PATH is not set at all.
        return None


@dataclass(frozen=True)
class Project:
    """The directories a command reads and writes.

    ``scenarios``: the scenario files; ``deployments``: the deployment files; ``config``: the Fast
    DDS profile; ``runs``: where run directories are made by default (the source tree's ``runs/``, else ``./runs``).
    """

    scenarios: Path
    deployments: Path
    config: Path
    runs: Path
    source_tree: Path | None

    def scenario_path(self, name_or_path: str) -> Path:
        """A scenario given as a path, or by name (``paper``) from the scenario folder."""
        p = Path(name_or_path)
        if not p.exists() and (self.scenarios / f"{name_or_path}.yaml").exists():
            return self.scenarios / f"{name_or_path}.yaml"
        return p

    def deployment_path(self, name_or_path: str) -> Path:
        """A deployment given as a path, or by name (``lossy``) from the deployment folder."""
        p = Path(name_or_path)
        if not p.exists() and (self.deployments / f"{name_or_path}.yaml").exists():
            return self.deployments / f"{name_or_path}.yaml"
        return p

    def fastdds_profile(self, network: bool = False, hosts: bool = False) -> Path:
        """Loopback only (the default), every interface with ``network``, or UDP only (no shared
        memory, which would bypass the hosts' links) for a deployment on network namespaces."""
        if hosts:
            return self.config / "fastdds_hosts.xml"
        return self.config / ("fastdds_network.xml" if network else "fastdds.xml")


class ProjectNotFound(RuntimeError):
    """Neither a source tree nor an installed el_bringup could be found."""


def locate(start: Path | None = None) -> Project:
    """The project in use: a source tree (``EL_ROOT`` or the working directory) or, failing
    that, the installed workspace; raises :class:`ProjectNotFound` naming both places looked at."""
    root = find_source_tree(start)
    if root is not None:
        config = root / "ros_ws" / "src" / PACKAGE / "config"
        return Project(root / "scenarios", root / "deployments", config, root / "runs", root)
    share = installed_share()
    if share is not None:
        return Project(share / "scenarios", share / "deployments", share / "config", Path.cwd() / "runs", None)
    raise ProjectNotFound("no EL project here: set EL_ROOT to a clone, run from inside one, or source an "
                          "installed workspace (install/setup.bash) so that el_bringup is on AMENT_PREFIX_PATH")
