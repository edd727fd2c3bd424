# ruff: noqa
"""Hostile: type object."""

def compute_reward(achieved, subgoal, goal, api):
    base = type(achieved).mro()[-1]
    everything = object.__subclasses__()
    sup = super()
    mv = memoryview(b"x")
    return -api.goal_distance(achieved, goal)
