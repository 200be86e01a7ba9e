# @package _global_
# ObjectWorld with the convolutional reward (spatial context), regularised for few demonstrations:
# a 3 x 3 receptive field, 16 channels, and (from the base preset) the 8 grid symmetries. docs/results.md.
defaults:
  - objectworld
  - override /model: conv
experiment_name: objectworld_conv
model:
  hidden: 16
  dilations: [1]
