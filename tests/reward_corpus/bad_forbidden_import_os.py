import os

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    os.getcwd()
    return -np.linalg.norm(achieved - goal, axis=-1)
