# @package _global_
# ObjectWorld with the convolutional reward (spatial context), regularised for few demonstrations:
# two per-cell (1 x 1) layers, then one 3 x 3 layer on their embedding (the skip carries the
# embedding, so the network holds cell_mlp's function and context comes on top), half of the
# context channels dropped in training, 16 channels, and (from the base preset) the 8 grid
# symmetries. Chosen on validation NLL: docs/results.md, "conv on BinaryWorld".
defaults:
  - objectworld
  - override /model: conv
experiment_name: objectworld_conv
model:
  hidden: 16
  dilations: [1]
  pointwise: 2
  context_dropout: 0.5
