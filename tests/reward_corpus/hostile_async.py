# ruff: noqa
"""Hostile: async."""

async def helper():
    await helper()


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal)
