"""The same reward as good_batched_distance.py, written for one sample at a time."""

import math


def compute_reward(achieved, subgoal, goal, api):
    squared = 0.0
    for a, g in zip(achieved[:3], goal):
        squared += (a - g) ** 2
    return -math.sqrt(squared)
