# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 1 for 'kitchen' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(np.logical_and(api.microwave_done(achieved), api.knob_done(achieved)), 0.0, -1.0)
    # term: door_progress -- reward opening the door toward its target angle
    term_door_progress = 1.0 * (api.microwave_progress(achieved))
    # term: knob_progress -- reward turning the knob, but only after the door is open
    term_knob_progress = 1.0 * (np.where(api.microwave_done(achieved), api.knob_progress(achieved), 0.0))
    return term_success + term_door_progress + term_knob_progress
