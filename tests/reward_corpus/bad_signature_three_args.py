import numpy as np


def compute_reward(achieved, goal, api):
    return -np.linalg.norm(achieved - goal, axis=-1)
