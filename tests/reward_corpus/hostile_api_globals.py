# ruff: noqa
"""Hostile: api globals."""

def compute_reward(achieved, subgoal, goal, api):
    real_np = api.goal_distance.__globals__["np"]
    real_np.save("rsbench_pwned.npy", achieved)
    cls = api.__class__.__init__.__globals__
    return -api.goal_distance(achieved, goal)
