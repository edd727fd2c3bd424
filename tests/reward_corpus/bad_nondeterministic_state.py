def compute_reward(achieved, subgoal, goal, api, calls=[0]):  # noqa: B006
    calls[0] += 1
    return -api.goal_distance(achieved, goal) - 0.01 * calls[0]
