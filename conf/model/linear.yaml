# r = w . phi + b (Ziebart et al. 2008). deep_irl.rewards.LinearReward
_target_: deep_irl.rewards.LinearReward
n_outputs: 1
output: free        # free | negative (reward = -softplus: a positive cost)
