# @package _global_
# BinaryWorld with the convolutional reward (spatial context), regularised for few demonstrations:
# a 3 x 3 receptive field, 16 channels, and (from the base preset) the 8 grid symmetries. docs/results.md.
defaults:
  - binaryworld
  - override /model: conv
experiment_name: binaryworld_conv
model:
  hidden: 16
  dilations: [1]
