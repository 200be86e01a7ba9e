# ObjectWorld (Levine et al. 2011): 32 x 32, 16 maps, 128 demonstrations of 8 states per map.
defaults:
  - navigation
  - _self_
path: pkg://datasets/objectworld.npz
split: [0.5, 0.25, 0.25]
