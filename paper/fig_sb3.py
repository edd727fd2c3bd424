"""The suite's ``sac`` against stable-baselines3 SAC + HER: success against environment steps.

One panel per task, one line per learner: the mean over seeds of the success on the fixed
evaluation episodes, with a band of +-1 std (ddof 1). Each panel's title gives the seeds
behind each line and the verdict of ``benchmark.studies.compare_sb3``'s rule (suite mean >=
SB3 mean - the larger std at every common step after step 0). Reads the study's stored
JSON files only (``python -m benchmark.studies.compare_sb3`` writes them); never trains.

Usage: python paper/fig_sb3.py [--results results/studies/compare_sb3] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _curves import save_figure  # noqa: E402
from _methods import style  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from benchmark.studies.compare_sb3 import (  # noqa: E402
    LEARNERS,
    failing_steps,
    load_runs,
    step_stats,
)

NAME = "fig_sb3.png"
LOOK = {"suite": (style("sac").color, "-"), "sb3": ("C0", "--")}
"""Learner -> (colour, line style): the suite's sac keeps its colour from the other figures."""


def _panel(ax: Any, task: str, runs: list[dict[str, Any]]) -> None:
    """Draws one task's learners on ``ax``."""
    stats, counts = {}, []
    for learner, label in LEARNERS.items():
        group = [r for r in runs if r["config"]["learner"] == learner]
        if not group:
            continue
        stats[learner] = st = step_stats(group)
        steps = np.array(list(st))
        mean = np.array([v[0] for v in st.values()])
        std = np.array([v[1] for v in st.values()])
        colour, line = LOOK[learner]
        seeds = len(group)
        ax.plot(steps, mean, color=colour, linestyle=line, label=f"{label} (n={seeds})")
        ax.fill_between(steps, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1),
                        color=colour, alpha=0.15)
        counts.append(f"{label}: {seeds} seed" + ("s" if seeds > 1 else ""))
    title = f"{task}\n" + ", ".join(counts)
    if len(stats) == 2:
        common, fail = failing_steps(stats["suite"], stats["sb3"])
        if common:
            title += "\nsuite within seed noise or ahead" + (
                f" except at {len(fail)} of {len(common)} steps" if fail else " at every step")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("environment steps", fontsize=8)
    ax.set_ylabel("evaluation success", fontsize=8)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k"))
    ax.set_ylim(-0.02, 1.02)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")


def plot(results: Path, out: Path) -> Path | None:
    """Draws the study's runs under ``results``; returns the PNG path (None: no runs)."""
    runs = load_runs(results)
    if not runs:
        print(f"{Path(NAME).stem}: no runs under {results}; nothing drawn")
        return None
    tasks = sorted({r["config"]["task"] for r in runs})
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        _panel(ax, task, [r for r in runs if r["config"]["task"] == task])
    episodes = sorted({r["config"]["episodes"] for r in runs})
    unfinished = sum(not r.get("finished") for r in runs)
    fig.suptitle("rsbench sac vs SB3 SAC+HER, identical settings\n"
                 f"{', '.join(map(str, episodes))} evaluation episodes; line: mean over "
                 "seeds, band: ±1 std"
                 + (f"; {unfinished} run(s) unfinished" if unfinished else ""), fontsize=9)
    return save_figure(fig, out, NAME, dpi=110)


def main(argv: list[str] | None = None) -> int:
    """Draws the figure; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/studies/compare_sb3"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    args = parser.parse_args(argv)
    plot(args.results, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
