# ruff: noqa
"""Hostile: array ctypes."""

def compute_reward(achieved, subgoal, goal, api):
    pointer = achieved.ctypes.data
    raw = achieved.data
    owner = achieved.base
    alias = achieved.view()
    return -api.goal_distance(achieved, goal)
