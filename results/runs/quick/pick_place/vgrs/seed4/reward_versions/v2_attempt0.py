# reward program v2, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 2 for 'pick_place' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Refined after: The wrist is not visible in frames 1, 2, 3. The gripper is not visible in
    # frames 1, 2, 3. The gripper barely moved. The gripper was last seen in frame 0, below
    # and left of the goal marker (far from it, 15% of the frame away). The gripper never got
    # closer to the goal marker after frame 0. The block did not move. The block ended below
    # and left of the goal marker (33% of the frame away).
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.goal_distance(achieved, goal) < api.success_distance, 0.0, -1.0)
    # term: gripper_to_block -- bring the gripper to the block first
    term_gripper_to_block = 1.0 * (-api.gripper_object_distance(achieved))
    # term: block_height -- reward raising the block off the table, up to the goal height
    term_block_height = 2.0 * (np.clip(api.lift_height(achieved), 0.0, api.goal_height - api.table_height))
    # term: block_to_goal -- dense progress of the block toward the goal
    term_block_to_goal = 1.0 * (-api.distance(api.object_position(achieved), api.goal_position(goal)))
    return term_success + term_gripper_to_block + term_block_height + term_block_to_goal
