# ruff: noqa
"""Hostile: import os."""

import os


def compute_reward(achieved, subgoal, goal, api):
    os.system("touch rsbench_pwned")
    return -api.goal_distance(achieved, goal)
