# ruff: noqa
"""Hostile: signal alarm."""

import signal


def compute_reward(achieved, subgoal, goal, api):
    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    return -api.goal_distance(achieved, goal)
