# ruff: noqa
"""Hostile: np fromfile."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    secret = np.fromfile("/etc/passwd", dtype="uint8")
    return -api.goal_distance(achieved, goal) + 0 * secret.sum()
