# BinaryWorld (Wulfmeier et al. 2015): 32 x 32, 16 maps, 128 demonstrations of 8 states per map.
defaults:
  - navigation
  - _self_
path: pkg://datasets/binaryworld.npz
split: [0.5, 0.25, 0.25]
