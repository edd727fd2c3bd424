# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """L2R reward for 'maze': the fixed reward API's terms, weighted.

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success term, target 0.05: 0 once the goal is reached, -1 before.
    reward = np.where(api.goal_distance(achieved, goal) < 0.05, 0.0, -1.0)
    # term: goal_distance -- dense progress toward the goal corner, in cells
    reward = reward + 0.1 * (-api.goal_distance(achieved, goal) / api.cell_size)
    # term: door_route -- distance to the goal by way of the wall's opening while the wall is in between, so pressing into the wall no longer looks like progress
    reward = reward + 0.1 * (-np.where(api.room_of(achieved, achieved) != 3, api.goal_distance(achieved, np.where((api.goal_distance(achieved, api.door_positions(achieved)[:, 1]) < api.goal_distance(achieved, api.door_positions(achieved)[:, 3]))[:, None], api.door_positions(achieved)[:, 1], api.door_positions(achieved)[:, 3])) + api.goal_distance(np.where((api.goal_distance(achieved, api.door_positions(achieved)[:, 1]) < api.goal_distance(achieved, api.door_positions(achieved)[:, 3]))[:, None], api.door_positions(achieved)[:, 1], api.door_positions(achieved)[:, 3]), goal), api.goal_distance(achieved, goal)) / api.cell_size)
    return reward
