"""The learning study (issue 29): does manipulation learn with reachable subgoals,
demonstrations used as Nair et al. (2018) use them, and exploration that keeps a grasp?

One column per task; rows: evaluation success against environment steps and against CPU
hours, the low level's own success (every subgoal; those that asked for a change, over all
windows and split by whether the robot held the block when the window started, ``_held``,
or not, ``_free``: the share of such windows that reached the subgoal; kitchen has no block
to hold, so only the unsplit row), and the high level's reward. Drawn from ``fig_budget``'s
code; reads stored results only.

Usage: python paper/fig_learning.py [--results results/runs] [--out paper/figures]
           [--profile learning] [--unfinished]
"""

from __future__ import annotations

import sys

from fig_budget import SUCCESS
from fig_budget import main as budget_main

ROWS = (  # (metric, x axis, y label)
    (SUCCESS, "step", "evaluation success"),
    (SUCCESS, "cpu_h", "evaluation success"),
    ("train/subgoal_reached", "step", "low level: subgoals reached"),
    ("train/asked_reached", "step", "moving subgoals reached,\nall windows"),
    ("train/asked_reached_free", "step", "moving subgoals reached,\nblock not held"),
    ("train/asked_reached_held", "step", "moving subgoals reached,\nblock held"),
    ("train/high_reward", "step", "high level: mean reward"),
)
PROFILE = "learning"


def main(argv: list[str] | None = None) -> int:
    return budget_main(argv, PROFILE, ROWS, "fig_learning.png", "Learning study", __doc__)


if __name__ == "__main__":
    sys.exit(main())
