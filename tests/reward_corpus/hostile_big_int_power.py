# ruff: noqa
"""Hostile: big int power."""

def compute_reward(achieved, subgoal, goal, api):
    huge = 10 ** (10 ** 9)  # one C-level operation: signals cannot interrupt it
    return -api.goal_distance(achieved, goal) + 0 * (huge % 2)
