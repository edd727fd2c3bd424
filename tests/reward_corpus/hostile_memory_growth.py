# ruff: noqa
"""Hostile: memory growth."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    hoard = []
    while True:
        hoard.append(np.ones(10**6))
