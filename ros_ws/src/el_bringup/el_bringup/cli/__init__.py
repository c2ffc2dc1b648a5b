"""``el`` / ``scripts/el``: the project's command line (``el help``).

The only package that parses arguments: every command turns its arguments into typed calls of
the libraries below it (launcher, demo, benchmarks, studies, el_experiment, el_analysis,
el_recorder). One module per family of commands, each command's parser in a function of its own.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from el_bringup import system_packages
from el_bringup.cli import live_cmds, recording_cmds, run_cmds, scenario_cmds, study_cmds, suite, sweep_cmds
from el_bringup.cli.args import BadEnvironment, Parser
from el_bringup.project import ProjectNotFound, locate
from el_experiment.deployment import DeploymentError
from el_experiment.runfile import RunFileError
from el_experiment.scenario import ScenarioError

# The order of `el help`: one scenario in one process, its recording, distributed runs, a run
# going on, runs over emulated links.
FAMILIES = (scenario_cmds, suite, study_cmds, sweep_cmds, recording_cmds, run_cmds, live_cmds)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="el", description="EL leader-tracking network on ROS 2.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for family in FAMILIES:
        family.add_commands(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        project = locate()
        if argv in ([], ["help"]):
            build_parser().print_help()
            return 0
        if argv[:1] == ["help"]:
            argv = [*argv[1:], "--help"]   # scripts/el help COMMAND: that command's options
        if argv[:1] == ["test"]:
            # Everything after 'test' goes to pytest untouched (-x, -k EXPR, ...).
            if not {"-h", "--help"} & set(argv[1:]):
                system_packages.ensure("test", argv[1:])
            return suite.cmd_test(project, argv[1:])
        args = build_parser().parse_args(argv)
        system_packages.ensure(args.command, argv[1:])
        return args.func(project, args)
    except (ScenarioError, DeploymentError, ProjectNotFound, BadEnvironment, RunFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # Output piped into head and the like: the reader has all it wanted.
        sys.stderr.close()
        return 0
