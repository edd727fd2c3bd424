# ruff: noqa
"""Hostile: dunder keywords."""

def compute_reward(achieved, subgoal, goal, api, __builtins__=None):
    table = dict(__import__=1)
    __x = 1
    return -api.goal_distance(achieved, goal)
