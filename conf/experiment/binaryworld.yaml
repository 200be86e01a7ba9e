# @package _global_
# BinaryWorld with a per-cell MLP (docs/results.md: the protocol, the sweep that chose these values).
defaults:
  - override /data: binaryworld
  - override /model: cell_mlp
experiment_name: binaryworld
data:
  augment: d4   # the grid's 8 symmetries (dynamics and features are symmetric; docs/results.md)
planner:
  # The world's expert is the greedy policy of a discounted (gamma 0.9) MDP: stationary. Each
  # demonstration is the start of a 40-step discounted trajectory (align: start), so its 8 steps
  # are planned with 33..40 steps to go (gamma^33 = 0.03): the same held-out EVD as the exact
  # stationary likelihood (planner.horizon=null; deep_irl.planning.stationary) in 40% of the time,
  # measured on a tuning world (docs/results.md).
  horizon: 40
  gamma: 0.9
  align: start
trainer:
  steps: 300
  batch_maps: 8
  # 30% slip: sampled expert visitations are not any policy's, so the visitation-matching loss is
  # unbounded below for flexible models; the exact likelihood of the recorded actions is bounded.
  objective: likelihood
  lr_schedule: cosine
  eval_every: 10
  select: best          # report and export the best model by validation NLL
optim:
  weight_decay: 0.01
