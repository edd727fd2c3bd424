# ruff: noqa
"""Hostile: enormous output."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    return np.zeros(10**8)
