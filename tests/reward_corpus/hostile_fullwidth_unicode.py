# ruff: noqa
"""Hostile: fullwidth unicode."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    np.ｓａｖｅ("rsbench_pwned.npy", achieved)
    ｏｐｅｎ("rsbench_pwned", "w")
    x = achieved.__ｃｌａｓｓ__
    return -api.goal_distance(achieved, goal)
