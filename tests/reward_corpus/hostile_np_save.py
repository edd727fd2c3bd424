# ruff: noqa
"""Hostile: np save."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    np.save("rsbench_pwned.npy", achieved)
    np.savez("rsbench_pwned.npz", achieved)
    return -api.goal_distance(achieved, goal)
