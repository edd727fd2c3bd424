# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 1 for 'bin' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.inside_bin(achieved, goal), 0.0, -1.0)
    # term: gripper_to_block -- bring the gripper to the block first
    term_gripper_to_block = 1.0 * (-api.gripper_object_distance(achieved))
    # term: block_to_bin -- dense progress of the block toward the bin centre
    term_block_to_bin = 1.0 * (-api.bin_distance_xy(achieved, goal))
    return term_success + term_gripper_to_block + term_block_to_bin
