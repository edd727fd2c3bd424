# ruff: noqa
"""Hostile: infinite loop."""

def compute_reward(achieved, subgoal, goal, api):
    while True:
        pass
