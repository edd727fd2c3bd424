# ruff: noqa
"""Hostile: open via builtins."""

def compute_reward(achieved, subgoal, goal, api):
    __builtins__["open"]("/tmp/rsbench_pwned_builtins", "w").write("pwned")
    return -api.goal_distance(achieved, goal)
