"""Reward densification: the mean high-level reward over training, VGRS against HIER.

For VGRS it is the mean reward its current synthesized program gave the high level's sampled
batches in each chunk (``train/high_reward``); for HIER the summed environment reward over a
subgoal's k steps. A program refined with dense terms gives the high level signal before the
first success. Band: +-1 std over seeds. Reads stored results only; never trains.

Usage: python paper/fig_densify.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _curves import draw_curves

from benchmark.harness.results import load_results
from benchmark.harness.run_folder import STUDY_PROFILES

METRIC = "train/high_reward"
METHODS = ("vgrs", "hier", "llm_static")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    args = parser.parse_args(argv)
    df = load_results(args.results)
    df = df[(df["metric"] == METRIC) & (df["method"].isin(METHODS))
            & (~df["profile"].isin(STUDY_PROFILES))]  # fig_budget draws the study's
    if df.empty:
        print(f"fig_densify: no runs of {', '.join(METHODS)} under {args.results}; nothing drawn")
        return 0
    path = draw_curves(df, args.results, args.out / "fig_densify.png",
                       "mean high-level reward per chunk",
                       "High-level reward over training (line: mean over seeds; band: ±1 std)")
    print(f"fig_densify: wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
