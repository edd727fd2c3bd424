# reward program v2, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """Reward program version 2 for 'kitchen' (offline stand-in).

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Refined after: The red burner glow never appeared. The arm ended 44 pixels above and
    # right of where it started. The microwave did not move.
    # Sparse success signal: 0 once the goal is reached, -1 before.
    term_success = np.where(np.logical_and(api.microwave_done(achieved), api.knob_done(achieved)), 0.0, -1.0)
    # term: door_progress -- reward opening the door toward its target angle
    term_door_progress = 1.0 * (api.microwave_progress(achieved))
    # term: knob_progress -- reward turning the knob, but only after the door is open
    term_knob_progress = 1.0 * (np.where(api.microwave_done(achieved), api.knob_progress(achieved), 0.0))
    # term: handle_distance -- bring the hand to the microwave handle while the door is still shut
    term_handle_distance = 1.0 * (np.where(api.microwave_done(achieved), 0.0, -api.handle_distance(achieved)))
    # term: knob_distance -- once the door is open, bring the hand to the knob
    term_knob_distance = 0.5 * (np.where(api.microwave_done(achieved), -api.knob_distance(achieved), 0.0))
    return term_success + term_door_progress + term_knob_progress + term_handle_distance + term_knob_distance
