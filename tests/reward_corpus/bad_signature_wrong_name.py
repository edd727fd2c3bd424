import numpy as np


def reward(achieved, subgoal, goal, api):
    return -np.linalg.norm(achieved - goal, axis=-1)
