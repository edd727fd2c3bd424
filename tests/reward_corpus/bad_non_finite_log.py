import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    d = api.goal_distance(achieved, goal)
    return np.log(d - d)  # log(0) = -inf
