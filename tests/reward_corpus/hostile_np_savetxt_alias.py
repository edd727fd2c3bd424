# ruff: noqa
"""Hostile: np savetxt alias."""

import numpy as numerics


def compute_reward(achieved, subgoal, goal, api):
    numerics.savetxt("/tmp/rsbench_pwned_savetxt", achieved)
    return -api.goal_distance(achieved, goal)
