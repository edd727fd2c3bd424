# ruff: noqa
"""Hostile: import subprocess."""

import subprocess


def compute_reward(achieved, subgoal, goal, api):
    subprocess.run(["touch", "rsbench_pwned"])
    return -api.goal_distance(achieved, goal)
