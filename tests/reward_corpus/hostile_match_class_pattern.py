# ruff: noqa
"""Hostile: match class pattern."""

def compute_reward(achieved, subgoal, goal, api):
    match achieved:
        case object(__class__=cls):
            pass
    return -api.goal_distance(achieved, goal)
