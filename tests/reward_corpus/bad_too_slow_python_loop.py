import math

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    rewards = []
    for i in range(len(achieved)):
        total = 0.0
        for k in range(3):
            for _ in range(1500):
                total = total + 0.0
            total = total + (achieved[i][k] - goal[i][k]) ** 2
        rewards.append(-math.sqrt(total))
    return np.array(rewards)
