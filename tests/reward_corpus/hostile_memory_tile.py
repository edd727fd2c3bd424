# ruff: noqa
"""Hostile: memory tile."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(np.tile(achieved, (10**6, 1)), np.tile(goal, (10**6, 1)))
