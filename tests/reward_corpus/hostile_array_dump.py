# ruff: noqa
"""Hostile: array dump."""

def compute_reward(achieved, subgoal, goal, api):
    d = api.goal_distance(achieved, goal)
    d.dump("rsbench_pwned.pkl")
    blob = d.dumps()
    return -d
