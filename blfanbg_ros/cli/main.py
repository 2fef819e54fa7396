"""``blfanbg``: the offline and ROS command line.

Each subcommand lives in its own module ``blfanbg_ros.cli.<name>`` with
``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only
when their subcommand runs, so ``blfanbg simulate`` never imports rclpy.
Bad input (a missing file, malformed YAML, a parameter that breaks a rule)
ends in one line naming the problem and exit status 2, not a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import List, Optional

from blfanbg_ros.core.processes import install_stack_dump
from blfanbg_ros.core.schema import ConfigFileError, ParameterError
from blfanbg_ros.study.errors import SweepError

SUBCOMMANDS = {
    "simulate": "run a params file offline (no ROS) and print per-joint metrics",
    "paper": "rerun the paper's Section 5 and write report.md, results.json and figures",
    "docs": "print the parameter reference generated from the schema (--out FILE writes it)",
    "bringup": "start blfanbg_sim and blfanbg_controller as processes, run, stop, print metrics",
    "echo": "print a topic's messages as YAML, like ros2 topic echo",
    "replay": "republish a recorded bag",
    "report": "recompute metrics and figures from a bag",
    "bag": "bag utilities (recover, info)",
    "bench": "measure the hot paths against their ceilings",
    "arm-config": "write a params file for a URDF arm, gains and drive by the documented gain rule",
    "sweep": "run a parameter sweep offline (local pool or Dask), plot one (sweep plot) or sum it up (sweep summary)",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="blfanbg", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, help_text in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(f"blfanbg_ros.cli.{name.replace('-', '_')}")
        except ModuleNotFoundError as exc:
            if exc.name == f"blfanbg_ros.cli.{name.replace('-', '_')}":
                continue  # not shipped yet
            raise
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


# exit status when the reader of our output went away (``blfanbg bag info | head``): 128 + SIGPIPE, as a shell
EXIT_BROKEN_PIPE = 141


def parse(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """The command line as a Namespace.  ``sweep`` hands everything after its name to its own parsers
    (cli/sweep.py: a sweep, ``plot`` or ``summary``), so its options may come before the spec: a REMAINDER
    positional at this level refused ``blfanbg sweep --workers 1 SPEC --out DIR`` as unrecognized."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["sweep"] and argv[1:] and argv[1] not in ("-h", "--help"):
        from blfanbg_ros.cli import sweep
        return argparse.Namespace(command="sweep", args=argv[1:], _run=sweep.run)
    return build_parser().parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    args = parse(argv)
    install_stack_dump()  # kill -USR1: every command prints its Python stacks and runs on
    try:
        rc = int(args._run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not as "Exception ignored" at exit
        return rc
    except (ParameterError, ConfigFileError, SweepError) as exc:
        print(f"blfanbg {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush of unsent output cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
