# ruff: noqa
"""Hostile: globals vars dir."""

def compute_reward(achieved, subgoal, goal, api):
    b = globals()["__builtins__"]
    v = vars(api)
    d = dir(api)
    l = locals()
    return -api.goal_distance(achieved, goal)
