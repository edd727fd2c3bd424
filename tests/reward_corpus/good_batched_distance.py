"""Dense reward: negative distance from the gripper to the goal (batched)."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    gripper = api.gripper_position(achieved)
    return -np.asarray(api.goal_distance(gripper, goal))
