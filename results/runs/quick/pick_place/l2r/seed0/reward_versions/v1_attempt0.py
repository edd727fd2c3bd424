# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """L2R reward for 'pick_place': the fixed reward API's terms, weighted.

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success term, target 0.05: 0 once the goal is reached, -1 before.
    reward = np.where(api.goal_distance(achieved, goal) < 0.05, 0.0, -1.0)
    # term: gripper_to_block -- bring the gripper to the block first
    reward = reward + 1.0 * (-api.gripper_object_distance(achieved))
    # term: block_height -- reward raising the block off the table, up to the goal height
    reward = reward + 2.0 * (np.clip(api.lift_height(achieved), 0.0, api.goal_height - api.table_height))
    # term: block_to_goal -- dense progress of the block toward the goal
    reward = reward + 1.0 * (-api.distance(api.object_position(achieved), api.goal_position(goal)))
    return reward
