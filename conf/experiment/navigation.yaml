# @package _global_
# The default experiment: Deep MaxEnt IRL on procedural outdoor maps with goals.
defaults:
  - override /data: navigation
experiment_name: navigation
model:
  output: negative     # rewards are costs: -softplus(.)
planner:
  reach_goal: true     # the MaxEnt distribution over paths that reach the goal
  horizon_factor: 1.5  # room for detours: each path of L cells is planned over 1.5 L steps
trainer:
  steps: 300
  batch_maps: 16
