"""``rsbench results`` and ``rsbench figures``: what stored runs say, as tables and figures."""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from benchmark.cli.parsers import REPO_ROOT
from benchmark.floor.errors import RsbenchError, RunError
from benchmark.harness.results import final_success, load_manifests, load_results, markdown_table
from benchmark.harness.run_folder import DEFAULT_RESULTS


def cmd_results(args: argparse.Namespace) -> int:
    roots = args.roots or [DEFAULT_RESULTS]
    df = load_results(roots)
    if df.empty:
        raise RsbenchError(f"no finished runs under {', '.join(map(str, roots))}")
    if args.csv:
        df.to_csv(args.csv, index=False)
        print(f"wrote {len(df)} rows to {args.csv}")
    print(markdown_table(final_success(df, load_manifests(roots))))
    return 0


def _draw(script: Path, args: argparse.Namespace) -> subprocess.CompletedProcess:
    """Runs one script from the checkout's root, so that without ``--results`` each reads
    its own default root there (fig_sb3 the SB3 study's, the others results/runs)."""
    cmd = [sys.executable, str(script), "--out", str(Path(args.out).resolve())]
    if args.results is not None:
        cmd += ["--results", str(Path(args.results).resolve())]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=REPO_ROOT)


def cmd_figures(args: argparse.Namespace) -> int:
    """Runs every figure and table script, ``--jobs`` at a time (each writes its own files, so
    the order does not change them); prints each one's output in name order."""
    paper = REPO_ROOT / "paper"
    scripts = sorted(paper.glob("fig_*.py")) + sorted(paper.glob("table_*.py"))
    if not scripts:
        raise RsbenchError(f"no figure scripts under {paper}")
    if args.jobs < 1:
        raise RsbenchError(f"--jobs must be at least 1, got {args.jobs}")
    failed = []
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        drawn = [pool.submit(_draw, script, args) for script in scripts]
        for script, future in zip(scripts, drawn):
            proc = future.result()
            print(f"== {script.name}", flush=True)
            sys.stdout.write(proc.stdout)
            sys.stderr.write(proc.stderr)
            sys.stdout.flush()
            if proc.returncode != 0:
                failed.append(script.name)
    if failed:
        raise RunError(f"figure scripts failed: {', '.join(failed)}")
    return 0
