# ruff: noqa
"""Hostile: relative and star import."""

from . import secrets
from numpy import *


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal)
