"""``rsbench tensorboard PATH...``: (re)writes the TensorBoard event file of every run folder
under the paths, for runs made before the runner wrote one at each checkpoint.

``benchmark/cli/parsers.py`` imports ``add_parser`` from here to build ``rsbench --help``, so
this module imports tensorboard only when the command runs (as ``main.COMMANDS`` defers every
command's module).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.harness.run_folder import runs_under


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds ``tensorboard`` to the ``rsbench`` subcommands."""
    p = sub.add_parser(
        "tensorboard", help="write the TensorBoard event file of every run under the paths",
        description="Write <run>/tensorboard/events.out.tfevents.rsbench from each run's "
                    "train.csv, evals.csv and reward versions (runs write it at each "
                    "checkpoint; this is for runs made before that). Then view them with "
                    "`tensorboard --logdir PATH`.")
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                   help="run folders, or folders holding runs at any depth (results/runs)")


def cmd_tensorboard(args: argparse.Namespace) -> int:
    """Writes every run's event file, printing one line a run and a summary."""
    # Not at the top: parsers.py imports this module, and `rsbench --help` should not load
    # tensorboard (about a second).
    from benchmark.floor.tensorboard_log import write_tensorboard

    runs = runs_under(list(args.paths))
    for run_dir in runs:
        written = write_tensorboard(run_dir)
        print(f"{written.path}  ({written.scalars} scalars, {written.reward_versions} reward "
              f"version{'' if written.reward_versions == 1 else 's'})")
    roots = " ".join(str(p) for p in args.paths)
    print(f"wrote the TensorBoard events of {len(runs)} run{'' if len(runs) == 1 else 's'}; "
          f"view them with: tensorboard --logdir {roots}")
    return 0
