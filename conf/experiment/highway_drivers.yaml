# @package _global_
# TTC-lattice IRL from highway-env's own drivers: a node reward over the TTC + traffic features,
# trained on densities 0.6 and 1.0 of one style (data.style, data.densities), driven closed loop
# by deep-irl-eval at any density (driving.density) on evaluation seeds never collected.
defaults:
  - override /data: highway_drivers
  - override /model: cell_mlp
experiment_name: highway_drivers   # the style is data.style
planner:
  horizon: 10          # the lattice's time layers (horizon_s 10 at 1 s per step)
  align: start         # a decision is made at the root, step 0, and planned over the whole lattice
trainer:
  objective: likelihood  # the likelihood of the driver's decisions from the root node
  steps: 300
  batch_maps: 64
  image_every: 0
