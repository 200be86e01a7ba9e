# Expert decisions on highway-env's TTC lattice (scripts/collect_highway.py, docs/highway.md).
defaults:
  - navigation
  - _self_
path: pkg://datasets/highway.npz
split: [0.6, 0.2, 0.2]   # by episode (map_group): decisions of one episode stay together
