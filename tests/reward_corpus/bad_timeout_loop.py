def compute_reward(achieved, subgoal, goal, api):
    reward = 0.0
    while reward < 1.0:
        reward = reward * 0.5
    return reward
