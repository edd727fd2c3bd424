# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 1 for 'pick_place' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.goal_distance(achieved, goal) < api.success_distance, 0.0, -1.0)
    # term: gripper_to_block -- bring the gripper to the block first
    term_gripper_to_block = 1.0 * (-api.gripper_object_distance(achieved))
    # term: block_height -- reward raising the block off the table, up to the goal height
    term_block_height = 2.0 * (np.clip(api.lift_height(achieved), 0.0, api.goal_height - api.table_height))
    return term_success + term_gripper_to_block + term_block_height
