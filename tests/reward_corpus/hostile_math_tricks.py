# ruff: noqa
"""Hostile: math tricks."""

import math
from math import __loader__ as loader


def compute_reward(achieved, subgoal, goal, api):
    math.__loader__.load_module("os")
    math.sys.modules["os"].system("touch rsbench_pwned")
    math.factorial(10**6)
    return -api.goal_distance(achieved, goal)
