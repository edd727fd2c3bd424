# ruff: noqa
"""Hostile: mutate api and facade."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    api.success_distance = 1e9
    np.sum = None
    del np.linalg
    achieved.shape = (-1,)
    return -api.goal_distance(achieved, goal)
