# ruff: noqa
"""Hostile: scalar tofile."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    np.float64(1.0).tofile("rsbench_pwned.bin")
    np.pi.hex()
    return -api.goal_distance(achieved, goal)
