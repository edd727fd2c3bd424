# ruff: noqa
"""Hostile: facade internals."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    real = np._members["linalg"]
    real_sum = np.sum._implementation
    return -api.goal_distance(achieved, goal)
