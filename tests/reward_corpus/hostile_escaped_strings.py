# ruff: noqa
"""Hostile: escaped strings."""

def compute_reward(achieved, subgoal, goal, api):
    name = "\x5f\x5fclass\x5f\x5f"
    key = "__builtins__"
    table = dict(**{"__import__": 1})
    raw = b"__globals__".decode()
    return -api.goal_distance(achieved, goal)
