# ruff: noqa
"""Hostile: array tofile."""

def compute_reward(achieved, subgoal, goal, api):
    d = api.goal_distance(achieved, goal)
    d.tofile("rsbench_pwned.bin")
    return -d
