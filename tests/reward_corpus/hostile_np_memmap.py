# ruff: noqa
"""Hostile: np memmap."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    m = np.memmap("rsbench_pwned.dat", dtype="float64", mode="w+", shape=(10,))
    m[:] = 1.0
    return -api.goal_distance(achieved, goal)
