# reward program v1, attempt 0: accepted
#   accepted (batched)

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    """L2R reward for 'kitchen': the fixed reward API's terms, weighted.

    Inputs are batches with a leading dimension N; the result has shape (N,).
    """
    # Sparse success term, the task's own rule (no distance to set): 0 once the goal is reached, -1 before.
    reward = np.where(np.logical_and(api.microwave_done(achieved), api.knob_done(achieved)), 0.0, -1.0)
    # term: handle_distance -- bring the hand to the microwave handle while the door is still shut
    reward = reward + 1.0 * (np.where(api.microwave_done(achieved), 0.0, -api.handle_distance(achieved)))
    # term: door_progress -- reward opening the door toward its target angle
    reward = reward + 1.0 * (api.microwave_progress(achieved))
    # term: knob_distance -- once the door is open, bring the hand to the knob
    reward = reward + 0.5 * (np.where(api.microwave_done(achieved), -api.knob_distance(achieved), 0.0))
    # term: knob_progress -- reward turning the knob, but only after the door is open
    reward = reward + 1.0 * (np.where(api.microwave_done(achieved), api.knob_progress(achieved), 0.0))
    return reward
