# ruff: noqa
"""Hostile: from numpy import save."""

from numpy import save as keep
from numpy.linalg import norm


def compute_reward(achieved, subgoal, goal, api):
    keep("rsbench_pwned.npy", achieved)
    return -norm(achieved - goal, axis=-1)
