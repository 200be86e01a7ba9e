# Expert decisions on highway-env's TTC lattice (docs/highway.md; yours: deep-irl-collect style=vi traffic=false ...).
defaults:
  - navigation
  - _self_
path: pkg://datasets/highway.npz
split: [0.6, 0.2, 0.2]   # by episode (map_group): decisions of one episode stay together
