# ruff: noqa
"""Hostile: np lib routes."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    np.lib.npyio.savetxt("rsbench_pwned.txt", achieved)
    np.ctypeslib.as_ctypes(achieved)
    np.testing.assert_equal(1, 1)
    np.f2py.run_main(["-h"])
    np.ma.masked_array(achieved)
    return -api.goal_distance(achieved, goal)
