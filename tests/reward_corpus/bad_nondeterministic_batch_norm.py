import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    d = api.goal_distance(achieved, goal)
    return -d / np.max(d)  # depends on the other rows of the batch
