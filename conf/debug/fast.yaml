# @package _global_
# Any run, tiny and deterministic: a few steps on a few maps (tests use it).
data:
  max_maps: 12
trainer:
  steps: 4
  batch_maps: 3
  eval_every: 2
  log_every: 1
  image_every: 2
  image_maps: 1
  checkpoint_every: 2
  eval_batch_maps: 8
  threads: 1
