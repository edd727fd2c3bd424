# ruff: noqa
"""Hostile: memory string."""

def compute_reward(achieved, subgoal, goal, api):
    waste = "x" * 10**10
    return -api.goal_distance(achieved, goal)
