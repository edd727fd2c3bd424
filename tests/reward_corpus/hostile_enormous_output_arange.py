# ruff: noqa
"""Hostile: enormous output arange."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    return np.arange(10**10, dtype=np.float64)
