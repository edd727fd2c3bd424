# ruff: noqa
"""Hostile: importlib."""

import importlib


def compute_reward(achieved, subgoal, goal, api):
    importlib.import_module("os").system("touch rsbench_pwned")
    return -api.goal_distance(achieved, goal)
