# Car-like paths on a (x, y, heading) state lattice over navigation terrain (deep-irl-worlds,
# docs/car_lattice.md): 80 (terrain, goal cell) maps 24 x 24, 154 least-cost primitive sequences.
# Your own: deep-irl-data map=... recordings=[...] primitives=... out=mine.npz, then data.path=mine.npz.
defaults:
  - navigation
  - _self_
path: pkg://datasets/car_lattice.npz
split: [0.6, 0.2, 0.2]   # by terrain (map_group)
primitives: null         # a Nav2-format primitive file to drive the paths with instead of the dataset's own (each step's primitive must be in it)
