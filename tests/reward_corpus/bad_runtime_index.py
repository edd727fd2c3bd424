import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    height = achieved[:, 7]  # reach states have 3 entries
    return -np.linalg.norm(achieved - goal, axis=-1) + height
