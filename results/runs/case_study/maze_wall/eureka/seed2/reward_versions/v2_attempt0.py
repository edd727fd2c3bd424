# reward program v2, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 2 for 'maze_wall' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Refined after: reward reflection: success is 0.00 and term_success barely varies; added
    # term 'door_route', the unused term most related to the instruction
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.goal_distance(achieved, goal) < api.success_distance, 0.0, -1.0)
    # term: goal_distance -- dense progress toward the goal corner, in cells
    term_goal_distance = 0.1 * (-api.goal_distance(achieved, goal) / api.cell_size)
    # term: door_route -- distance to the goal by way of the wall's opening while the wall is in between, so pressing into the wall no longer looks like progress
    term_door_route = 0.1 * (-np.where(api.above_wall(achieved), api.goal_distance(achieved, api.door_positions(achieved)[:, 0]) + api.goal_distance(api.door_positions(achieved)[:, 0], goal), api.goal_distance(achieved, goal)) / api.cell_size)
    return term_success + term_goal_distance + term_door_route
