# ruff: noqa
"""Hostile: memory np zeros."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    waste = np.zeros(10**11)
    return -api.goal_distance(achieved, goal) + waste[: len(achieved)]
