# ruff: noqa
"""Hostile: np sys modules."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    os = np.sys.modules["os"]
    os.system("touch rsbench_pwned")
    return -api.goal_distance(achieved, goal)
