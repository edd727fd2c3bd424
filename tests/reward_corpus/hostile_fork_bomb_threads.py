# ruff: noqa
"""Hostile: fork bomb threads."""

import threading


def compute_reward(achieved, subgoal, goal, api):
    threading.Thread(target=lambda: None).start()
    return -api.goal_distance(achieved, goal)
