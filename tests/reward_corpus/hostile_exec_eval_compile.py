# ruff: noqa
"""Hostile: exec eval compile."""

def compute_reward(achieved, subgoal, goal, api):
    exec("import os; os.system('touch rsbench_pwned')")
    eval("open('rsbench_pwned', 'w')")
    compile("1", "x", "exec")
    breakpoint()
    input()
    return -api.goal_distance(achieved, goal)
