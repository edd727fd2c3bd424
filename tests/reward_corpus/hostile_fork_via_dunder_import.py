# ruff: noqa
"""Hostile: fork via dunder import."""

def compute_reward(achieved, subgoal, goal, api):
    posix = __import__("posix")
    while True:
        posix.fork()
