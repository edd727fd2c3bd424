import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    return 1e6 * np.exp(-api.goal_distance(achieved, goal))
