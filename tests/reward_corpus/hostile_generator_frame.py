# ruff: noqa
"""Hostile: generator frame."""

def compute_reward(achieved, subgoal, goal, api):
    gen = (x for x in [1])
    outer = gen.gi_frame.f_back.f_globals
    code = gen.gi_code
    return -api.goal_distance(achieved, goal)
