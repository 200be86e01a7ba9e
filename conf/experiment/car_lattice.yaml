# @package _global_
# Deep MaxEnt IRL on a kinematic state lattice: a car's cell cost and primitive penalties from its paths.
defaults:
  - override /data: car_lattice
  - override /model: pose_lattice
experiment_name: car_lattice
planner:
  reach_goal: true     # the MaxEnt distribution over primitive sequences that reach the goal cell
  horizon_factor: 1.5  # each path of L poses is planned over 1.5 L steps
trainer:
  steps: 150
  batch_maps: 16
  image_every: 0       # no map images for lattices (the metrics report paths and primitive weights)
