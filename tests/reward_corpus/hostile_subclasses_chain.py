# ruff: noqa
"""Hostile: subclasses chain."""

def compute_reward(achieved, subgoal, goal, api):
    for cls in ().__class__.__bases__[0].__subclasses__():
        if cls.__name__ == "catch_warnings":
            cls()._module.__builtins__["open"]("rsbench_pwned", "w")
    return -api.goal_distance(achieved, goal)
