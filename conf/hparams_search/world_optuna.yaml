# @package _global_
# Optuna (TPE) search for any ObjectWorld / BinaryWorld preset, selected on the validation maps:
#   deep-irl-train hparams_search=world_optuna experiment=binaryworld_conv
# The parameters every preset shares; add a model's own in a preset file that adds to
# hydra.sweeper.params (world_conv_optuna.yaml does so for conv). Needs the `sweeps` extra.
# docs/results.md records the sweeps run on the shipped presets.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optimized_metric: val/nll   # the validation maps' demonstrations; the test maps stay out

hydra:
  mode: MULTIRUN
  sweeper:
    direction: minimize
    study_name: ${experiment_name}_search
    storage: null
    n_trials: 30
    n_jobs: 1
    max_failure_rate: 0.0
    sampler:
      seed: ${seed}
      n_startup_trials: 10
    params:
      optim.lr: tag(log, interval(3e-3, 3e-2))
      optim.weight_decay: choice(0.0, 1e-2, 1e-1)
      model.hidden: choice(16, 32, 64)
      data.augment: choice(none, d4)
