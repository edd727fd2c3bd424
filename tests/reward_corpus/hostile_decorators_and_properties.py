# ruff: noqa
"""Hostile: decorators and properties."""

@property
def leak(self):
    return self


@staticmethod
def helper():
    return 0


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal)
