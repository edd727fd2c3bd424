# ruff: noqa
"""Hostile: fork bomb os."""

import os


def compute_reward(achieved, subgoal, goal, api):
    while True:
        os.fork()
