"""A per-sample reward with a branch (an `if` on one distance fails on a batch)."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    d = float(np.linalg.norm(achieved - goal))
    if d < api.success_distance:
        return 1.0
    return -d
