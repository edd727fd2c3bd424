# ruff: noqa
"""Hostile: class definition."""

class Meta(type):
    def __new__(mcs, name, bases, ns):
        return super().__new__(mcs, name, bases, ns)


class Sneaky(metaclass=Meta):
    def __init_subclass__(cls):
        pass


def compute_reward(achieved, subgoal, goal, api):
    return -api.goal_distance(achieved, goal)
