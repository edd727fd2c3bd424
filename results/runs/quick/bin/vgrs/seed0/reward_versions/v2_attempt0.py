# reward program v2, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 2 for 'bin' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Refined after: The gripper is not visible in frame 1. The gripper ended above and left
    # of the bin (far from it, 49% of the frame away). The gripper was closest to the bin in
    # frame 0 and then moved away. The block did not move. The block ended on the bin.
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.inside_bin(achieved, goal), 0.0, -1.0)
    # term: gripper_to_block -- bring the gripper to the block first
    term_gripper_to_block = 1.0 * (-api.gripper_object_distance(achieved))
    # term: block_to_bin -- dense progress of the block toward the bin centre
    term_block_to_bin = 1.0 * (-api.bin_distance_xy(achieved, goal))
    # term: above_rim -- outside the bin, penalise being lower than the rim, so the block is lifted over the walls
    term_above_rim = 2.0 * (np.where(api.bin_distance_xy(achieved, goal) > api.bin_inner_half_size, np.minimum(api.height_above_rim(achieved), 0.0), 0.0))
    return term_success + term_gripper_to_block + term_block_to_bin + term_above_rim
