# @package _global_
# TTC-lattice IRL from highway-env's own drivers: a node reward over the TTC + traffic features,
# trained on densities 0.6 and 1.0 of one style (data.style, data.densities), driven closed loop
# by deep-irl-eval at any density (driving.density) on evaluation seeds never collected.
defaults:
  - override /data: highway_drivers
  - override /model: cell_mlp
experiment_name: highway_drivers   # the style is data.style
driving:               # how deep-irl-eval drives this run's reward (its driving.choice / driving.collision_cost
                       # default to these; docs/highway_results.md, "Safe on every seed")
  choice: greedy       # the best root action (sample: a draw from the MaxEnt policy, measured less safe)
  collision_cost: 10.0 # a fixed cost per step in a predicted collision node, added to the learned reward
  temperature: 1.0     # with choice=sample: draw from the policy sharpened to p^(1/temperature) (0.5 recovers the
                       # drivers' lane changes but crashed one seed 4 times in 40: docs/highway_results.md)
planner:
  horizon: 10          # the lattice's time layers (horizon_s 10 at 1 s per step)
  align: start         # a decision is made at the root, step 0, and planned over the whole lattice
trainer:
  objective: likelihood  # the likelihood of the driver's decisions from the root node
  steps: 1500          # 300 underfits (test NLL 0.375 against 0.294 for aggressive seed 0): its policy is too
                       # flat, and the argmax changes lane about half as often as the drivers
  batch_maps: 64
  image_every: 0
