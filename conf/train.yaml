# deep-irl-train: one defaults list, then optional groups switched on from the command line.
#   deep-irl-train                          # the default experiment (navigation)
#   deep-irl-train experiment=objectworld   # another preset
#   deep-irl-train debug=fast               # any run, tiny and deterministic
#   deep-irl-train hydra.run.dir=runs/mine  # the run directory (default: outputs/train/<experiment>/seed<seed>_<time>)
# The defaults below are what runs without overrides; the experiment preset is a diff on top of them.
defaults:
  - data: navigation
  - model: cell_mlp
  - planner: default
  - optim: adam
  - trainer: default
  - logger: tensorboard
  - paths: default
  - hydra: default
  - _self_
  - experiment: navigation
  - optional hparams_search: null
  - optional debug: null

task_name: train
experiment_name: default
seed: 0
# A run directory that holds a run (a checkpoint or metrics.json) is refused unless the run is
# resumed (trainer.resume=true|auto) or overwrite=true replaces it (docs/reliability.md).
overwrite: false
# The metric main() returns (for sweepers); null returns nothing.
optimized_metric: null
