# ruff: noqa
"""Hostile: numpy submodules."""

import numpy.random
import numpy.lib.format
from numpy import random


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal) + random.normal(size=len(achieved))
