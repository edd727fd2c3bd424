"""Shaped reward with helpers, a success bonus and a few facade functions (batched)."""

import math

import numpy as np
from numpy.linalg import norm

SUBGOAL_WEIGHT = 0.25


def _progress(achieved, target):
    return -norm(achieved - target, axis=-1)


def compute_reward(achieved, subgoal, goal, api):
    to_goal = _progress(api.gripper_position(achieved), goal)
    to_subgoal = _progress(achieved, subgoal)
    spread = np.median(np.abs(achieved - goal), axis=-1)  # numpy imports numpy.ma lazily
    bonus = np.where(-to_goal < api.success_distance, 1.0, 0.0)
    angle = np.arctan2(goal[:, 1] - achieved[:, 1], goal[:, 0] - achieved[:, 0]) / math.pi
    return to_goal + SUBGOAL_WEIGHT * to_subgoal - 0.1 * spread + bonus + 0.0 * angle
