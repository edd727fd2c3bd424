# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """L2R reward for 'bin': the fixed reward API's terms, weighted.

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success term, the task's own rule (no distance to set): 0 once the goal is reached, -1 before.
    reward = np.where(api.inside_bin(achieved, goal), 0.0, -1.0)
    # term: gripper_to_block -- bring the gripper to the block first
    reward = reward + 1.0 * (-api.gripper_object_distance(achieved))
    # term: above_rim -- outside the bin, penalise being lower than the rim, so the block is lifted over the walls
    reward = reward + 2.0 * (np.where(api.bin_distance_xy(achieved, goal) > api.bin_inner_half_size, np.minimum(api.height_above_rim(achieved), 0.0), 0.0))
    # term: block_to_bin -- dense progress of the block toward the bin centre
    reward = reward + 1.0 * (-api.bin_distance_xy(achieved, goal))
    return reward
