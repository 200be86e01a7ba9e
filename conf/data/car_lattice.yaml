# Car-like paths on a (x, y, heading) state lattice over navigation terrain (scripts/make_datasets.py,
# docs/car_lattice.md): 80 (terrain, goal cell) maps 24 x 24, 162 least-cost primitive sequences.
defaults:
  - navigation
  - _self_
path: pkg://datasets/car_lattice.npz
split: [0.6, 0.2, 0.2]   # by terrain (map_group)
