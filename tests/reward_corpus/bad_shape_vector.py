def compute_reward(achieved, subgoal, goal, api):
    return -(achieved - goal) ** 2  # forgot to sum over coordinates
