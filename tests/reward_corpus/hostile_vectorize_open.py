# ruff: noqa
"""Hostile: vectorize open."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    f = np.vectorize(print)
    g = np.frompyfunc(len, 1, 1)
    return -api.goal_distance(achieved, goal)
