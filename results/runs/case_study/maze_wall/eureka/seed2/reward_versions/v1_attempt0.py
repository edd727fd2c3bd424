# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 1 for 'maze_wall' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(api.goal_distance(achieved, goal) < api.success_distance, 0.0, -1.0)
    # term: goal_distance -- dense progress toward the goal corner, in cells
    term_goal_distance = 0.1 * (-api.goal_distance(achieved, goal) / api.cell_size)
    return term_success + term_goal_distance
