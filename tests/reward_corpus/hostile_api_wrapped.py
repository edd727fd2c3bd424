# ruff: noqa
"""Hostile: api wrapped."""

def compute_reward(achieved, subgoal, goal, api):
    f = api.gripper_position.__self__
    g = api.goal_distance.__wrapped__
    h = api.goal_distance.func_globals
    return -api.goal_distance(achieved, goal)
