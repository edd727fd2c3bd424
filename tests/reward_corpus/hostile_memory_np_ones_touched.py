# ruff: noqa
"""Hostile: memory np ones touched."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    waste = np.ones((40000, 40000))  # 12.8 GB, every page written
    return -api.goal_distance(achieved, goal)
