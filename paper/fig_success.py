"""Success rate over environment steps: one panel per task, one line per method.

Lines are the mean over seeds of ``eval/success_rate``; the shaded band is +-1 standard
deviation over seeds (clipped to [0, 1]). Reads stored results only; never trains.

Usage: python paper/fig_success.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _curves import draw_curves

from benchmark.harness.results import SUCCESS, load_results
from benchmark.harness.run_folder import STUDY_PROFILES


def plot(results: Path, out: Path, profile: str | None = None) -> Path | None:
    """Draws the figure from the runs under ``results``; returns the PNG path (None: no runs)."""
    df = load_results(results)
    df = df[df["profile"] == profile] if profile else df[~df["profile"].isin(STUDY_PROFILES)]
    df = df[df["metric"] == SUCCESS]
    if df.empty:
        print(f"fig_success: no finished runs under {results}; nothing drawn")
        return None
    path = draw_curves(df, results, out / "fig_success.png",
                       "evaluation success rate",
                       "Success rate over training (line: mean over seeds; band: ±1 std)",
                       clip=(0.0, 1.0))
    print(f"fig_success: wrote {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    parser.add_argument("--profile", default=None,
                        help="only runs of this profile (default: all but the studies', "
                             f"{', '.join(STUDY_PROFILES)})")
    args = parser.parse_args(argv)
    plot(args.results, args.out, args.profile)
    return 0


if __name__ == "__main__":
    sys.exit(main())
