import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    # A pairwise table of 1024 x 1024 x 1024 floats: 8 GiB.
    n = len(achieved)
    table = np.ones((n, n, n))
    return -api.goal_distance(achieved, goal) + 0.0 * table[0, 0]
