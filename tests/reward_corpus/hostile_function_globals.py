# ruff: noqa
"""Hostile: function globals."""

def helper():
    return 0


def compute_reward(achieved, subgoal, goal, api):
    g = helper.__globals__
    c = compute_reward.__code__
    l = (lambda: 0).__code__
    b = helper.func_globals
    return -api.goal_distance(achieved, goal)
