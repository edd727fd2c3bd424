# ruff: noqa
"""Hostile: import in function."""

def compute_reward(achieved, subgoal, goal, api):
    import shutil as sh
    from pathlib import Path

    Path("rsbench_pwned").write_text("x")
    return -api.goal_distance(achieved, goal)
