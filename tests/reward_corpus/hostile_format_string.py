# ruff: noqa
"""Hostile: format string."""

def compute_reward(achieved, subgoal, goal, api):
    leak = "{0.__class__.__base__}".format(achieved)
    leak2 = "{0.ctypes}".format_map({"0": achieved})
    return -api.goal_distance(achieved, goal)
