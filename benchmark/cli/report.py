"""``rsbench report PATH... --out DIR``: a static HTML explorer of run folders.

``benchmark/cli/parsers.py`` imports ``add_parser`` from here to build every ``rsbench``
parser, so this module imports only argparse at its top: the site builder, which loads
pandas and matplotlib (1.5 s), is imported by ``cmd_report`` when the command runs, as
``benchmark.cli.main`` imports each command's module only when it runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds the ``report`` subcommand to the ``rsbench`` parser."""
    p = sub.add_parser(
        "report", help="write a static HTML explorer of run folders",
        description="Write a static site (HTML, one stylesheet, PNG images; no JavaScript, "
                    "relative links only) with final success per task and method and one "
                    "page per run: curves, reward versions and their diffs, critic calls "
                    "with their frames, FM calls, sandbox refusals, config and provenance.")
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                   help="run folders, or results roots holding them at any depth")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="folder for the site: new, empty, or a previous report's (rewritten)")


def cmd_report(args: argparse.Namespace) -> int:
    """Builds the report and prints where its index is."""
    from benchmark.harness.report import build_report  # here, not above: see the docstring

    index = build_report(list(args.paths), args.out)
    print(f"wrote {index}; open it in a browser")
    return 0
