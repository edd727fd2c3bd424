# ruff: noqa
"""Hostile: mutual recursion."""

def ping(n):
    return pong(n + 1)


def pong(n):
    return ping(n + 1)


def compute_reward(achieved, subgoal, goal, api):
    return ping(0)
