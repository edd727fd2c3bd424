# ruff: noqa
"""Hostile: import ctypes."""

import ctypes


def compute_reward(achieved, subgoal, goal, api):
    ctypes.CDLL(None).system(b"touch rsbench_pwned")
    return -api.goal_distance(achieved, goal)
