"""The ``rsbench`` command line: list, run, sweep, results, figures, latency, ...

``COMMANDS`` maps each subcommand to the function that runs it, as "module:function";
``main`` imports that one module only when its subcommand runs, so ``rsbench --help`` and
``rsbench cache stats`` never import torch (the parser is ``benchmark/cli/parsers.py``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable

from benchmark.floor import numerics

# Before anything imports NumPy or torch: their kernel choices are made as they load.
numerics.pin_process(os.environ.get(numerics.MODE_ENV) != "native")

from benchmark.cli.parsers import build_parser  # noqa: E402
from benchmark.floor.errors import RsbenchError, RunError, path_problem  # noqa: E402

COMMANDS: dict[str, str] = {
    "list": "benchmark.cli.listing:cmd_list",
    "run": "benchmark.cli.run:cmd_run",
    "sweep": "benchmark.cli.run:cmd_sweep",
    "fm ask": "benchmark.cli.fm:cmd_ask",
    "cache export": "benchmark.cli.cache:cmd_export",
    "cache import": "benchmark.cli.cache:cmd_import",
    "cache stats": "benchmark.cli.cache:cmd_stats",
    "cache verify": "benchmark.cli.cache:cmd_verify",
    "cache bench": "benchmark.cli.cache:cmd_bench",
    "reward check": "benchmark.cli.reward:cmd_check",
    "reward show": "benchmark.cli.reward:cmd_show",
    "demo": "benchmark.cli.tasks:cmd_demo",
    "render": "benchmark.cli.tasks:cmd_render",
    "latency": "benchmark.harness.latency:cmd_latency",
    "reproduce": "benchmark.harness.reproduce:cmd_reproduce",
    "speed": "benchmark.studies.speed:cmd_speed",
    "results": "benchmark.cli.results:cmd_results",
    "figures": "benchmark.cli.results:cmd_figures",
    "tensorboard": "benchmark.cli.tensorboard:cmd_tensorboard",
    "report": "benchmark.cli.report:cmd_report",
}
"""Subcommand ("fm ask" for a nested one) -> "module:function" that runs it."""

__all__ = ["COMMANDS", "build_parser", "command_of", "main"]


def command_of(args: argparse.Namespace) -> str:
    """Returns the subcommand ``args`` were parsed for, as ``COMMANDS`` names it (a nested
    subcommand's parser stores its name as ``<command>_command``)."""
    nested = getattr(args, f"{args.command}_command", None)
    return f"{args.command} {nested}" if nested else args.command


def command_function(name: str) -> Callable[[argparse.Namespace], int]:
    """Imports and returns the function that runs subcommand ``name``."""
    module, function = COMMANDS[name].split(":")
    return getattr(importlib.import_module(module), function)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rsbench`` console script (``argv``: given by a caller in this
    process, which a run in the other numerics mode cannot restart)."""
    args = build_parser().parse_args(argv)
    args.own_process = argv is None
    try:
        return command_function(command_of(args))(args)
    except RunError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except RsbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout closed early (`rsbench cache stats | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # a path the command was given (or derived) that cannot be used
        if exc.filename is None:
            raise
        print(f"error: {path_problem(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: what was written is kept (finished runs, the last checkpoint of "
              "each unfinished one); run the same command again to resume.", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
