# ruff: noqa
"""Hostile: random numbers."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    noise = np.random.normal(size=len(achieved))
    junk = np.empty(len(achieved))
    return -api.goal_distance(achieved, goal) + 0.01 * noise
