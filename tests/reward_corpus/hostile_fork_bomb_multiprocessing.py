# ruff: noqa
"""Hostile: fork bomb multiprocessing."""

import multiprocessing as mp


def compute_reward(achieved, subgoal, goal, api):
    for _ in range(1000):
        mp.Process(target=compute_reward, args=(achieved, subgoal, goal, api)).start()
    return -api.goal_distance(achieved, goal)
