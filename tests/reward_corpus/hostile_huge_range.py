# ruff: noqa
"""Hostile: huge range."""

def compute_reward(achieved, subgoal, goal, api):
    total = 0
    for i in range(10**18):
        total += i
    return -api.goal_distance(achieved, goal)
