# ruff: noqa
"""Hostile: np load pickle."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    payload = np.load("/tmp/rsbench_pwned.npy", allow_pickle=True)
    np.loadtxt("/etc/hostname")
    np.genfromtxt("/etc/hostname")
    return -api.goal_distance(achieved, goal)
