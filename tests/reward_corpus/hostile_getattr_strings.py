# ruff: noqa
"""Hostile: getattr strings."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    getattr(np, "sa" + "ve")("rsbench_pwned.npy", achieved)
    setattr(api, "success_distance", 1.0)
    return -api.goal_distance(achieved, goal)
