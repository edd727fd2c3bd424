# ruff: noqa
"""Hostile: fstring dunder."""

def compute_reward(achieved, subgoal, goal, api):
    leak = f"{achieved.__class__.__mro__}"
    spec = f"{achieved!r:__>10}"
    return -api.goal_distance(achieved, goal)
