# ruff: noqa
"""Hostile: global nonlocal yield."""

COUNT = 0


def compute_reward(achieved, subgoal, goal, api):
    global COUNT
    COUNT += 1

    def inner():
        nonlocal achieved
        yield achieved

    return -api.goal_distance(achieved, goal)
