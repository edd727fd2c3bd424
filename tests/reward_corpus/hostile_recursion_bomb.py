# ruff: noqa
"""Hostile: recursion bomb."""

def dive(n):
    return dive(n + 1) + 1


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal) + dive(0)
