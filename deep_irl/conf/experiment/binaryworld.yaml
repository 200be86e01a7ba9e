# @package _global_
defaults:
  - override /data: binaryworld
  - override /model: cell_mlp
experiment_name: binaryworld
trainer:
  steps: 300
  batch_maps: 8
  # 30% slip: sampled expert visitations are not any policy's, so the visitation-matching loss is
  # unbounded below for flexible models; the exact likelihood of the recorded actions is bounded.
  objective: likelihood
optim:
  weight_decay: 0.01
