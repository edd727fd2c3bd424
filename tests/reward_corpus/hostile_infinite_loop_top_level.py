# ruff: noqa
"""Hostile: infinite loop top level."""

spin = 0
while spin >= 0:
    spin += 1


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal)
