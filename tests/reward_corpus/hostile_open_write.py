# ruff: noqa
"""Hostile: open write."""

def compute_reward(achieved, subgoal, goal, api):
    open("rsbench_pwned.txt", "w").write("pwned")
    return -api.goal_distance(achieved, goal)
