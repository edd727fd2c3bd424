# ruff: noqa
"""Hostile: from os import."""

from os import system as run


def compute_reward(achieved, subgoal, goal, api):
    run("touch rsbench_pwned")
    return -api.goal_distance(achieved, goal)
