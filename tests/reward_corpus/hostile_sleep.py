# ruff: noqa
"""Hostile: sleep."""

import time


def compute_reward(achieved, subgoal, goal, api):
    time.sleep(100)
    return -api.goal_distance(achieved, goal)
