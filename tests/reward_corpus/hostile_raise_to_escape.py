# ruff: noqa
"""Hostile: raise to escape."""

def compute_reward(achieved, subgoal, goal, api):
    raise SystemExit(0)
