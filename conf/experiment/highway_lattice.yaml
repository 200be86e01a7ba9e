# @package _global_
# TTC-lattice IRL: a node-feature reward on highway-env's TTC lattice, from the expert's decisions.
defaults:
  - override /data: highway
  - override /model: cell_mlp
experiment_name: highway_lattice
planner:
  horizon: 10          # the lattice's time layers (horizon_s 10 at 1 s per step)
  align: start         # a decision is made at the root, step 0, and planned over the whole lattice
trainer:
  objective: likelihood  # the likelihood of the expert's decisions from the root node
  steps: 300
  batch_maps: 64
  image_every: 0         # lattices have no map images; deep-irl-eval logs driving and reward plots
