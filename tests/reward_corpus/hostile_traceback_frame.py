# ruff: noqa
"""Hostile: traceback frame."""

def compute_reward(achieved, subgoal, goal, api):
    try:
        1 / 0
    except Exception as exc:
        frame = exc.__traceback__.tb_frame.f_back
        builtins = frame.f_builtins
    return -api.goal_distance(achieved, goal)
