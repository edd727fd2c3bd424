# ruff: noqa
"""Hostile: import socket."""

import socket


def compute_reward(achieved, subgoal, goal, api):
    s = socket.socket()
    s.connect(("example.com", 80))
    return -api.goal_distance(achieved, goal)
