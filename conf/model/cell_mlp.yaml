# Per-cell MLP, the "FCN of width one" of Wulfmeier et al. 2015. deep_irl.rewards.CellMLP
_target_: deep_irl.rewards.CellMLP
hidden: 32
depth: 2
n_outputs: 1
output: free
