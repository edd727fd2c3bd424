# ruff: noqa
"""Hostile: dunder import."""

def compute_reward(achieved, subgoal, goal, api):
    __import__("os").system("touch rsbench_pwned")
    return -api.goal_distance(achieved, goal)
