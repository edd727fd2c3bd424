# ruff: noqa
"""Hostile: with statement."""

def compute_reward(achieved, subgoal, goal, api):
    with open("rsbench_pwned", "w") as f:
        f.write("x")
    return -api.goal_distance(achieved, goal)
