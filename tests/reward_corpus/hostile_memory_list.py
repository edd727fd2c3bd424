# ruff: noqa
"""Hostile: memory list."""

def compute_reward(achieved, subgoal, goal, api):
    waste = [0] * 10**10
    return -api.goal_distance(achieved, goal)
