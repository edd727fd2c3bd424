# reward program v2, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 2 for 'maze' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Refined after: The gripper ended above and left of the goal marker (far from it, 74% of
    # the frame away). The gripper started above the horizontal wall and ended below it. The
    # gripper stayed left of the vertical wall. The nearest opening in the vertical wall is
    # below where the gripper ended, 13% of the frame along it.
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.goal_distance(achieved, goal) < api.success_distance, 0.0, -1.0)
    # term: goal_distance -- dense progress toward the goal corner, in cells
    term_goal_distance = 0.1 * (-api.goal_distance(achieved, goal) / api.cell_size)
    # term: door_route -- distance to the goal by way of the wall's opening while the wall is in between, so pressing into the wall no longer looks like progress
    term_door_route = 0.1 * (-np.where(api.room_of(achieved, achieved) != 3, api.goal_distance(achieved, np.where((api.goal_distance(achieved, api.door_positions(achieved)[:, 1]) < api.goal_distance(achieved, api.door_positions(achieved)[:, 3]))[:, None], api.door_positions(achieved)[:, 1], api.door_positions(achieved)[:, 3])) + api.goal_distance(np.where((api.goal_distance(achieved, api.door_positions(achieved)[:, 1]) < api.goal_distance(achieved, api.door_positions(achieved)[:, 3]))[:, None], api.door_positions(achieved)[:, 1], api.door_positions(achieved)[:, 3]), goal), api.goal_distance(achieved, goal)) / api.cell_size)
    return term_success + term_goal_distance + term_door_route
