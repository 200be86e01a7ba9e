# @package _global_
# Optuna (TPE) search for the ObjectWorld experiment, selected on the validation maps.
#   deep-irl-train hparams_search=objectworld_optuna
#   deep-irl-train hparams_search=objectworld_optuna hydra/launcher=joblib \
#       hydra.sweeper.n_jobs=4 hydra.launcher.n_jobs=4
# Needs the `sweeps` extra (pip install -e '.[sweeps]'). See docs/training.md (Sweeps).
defaults:
  - override /experiment: objectworld
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

# What main() returns to the sweeper: the mean negative log-likelihood of the validation maps'
# demonstrations (lower is better); the test maps stay out of the search. ObjectWorld's true reward
# is known, so val/evd (expected value difference, lower is better) is the classic alternative.
optimized_metric: val/nll

hydra:
  mode: MULTIRUN          # a search is always a multirun, with or without -m
  sweeper:
    direction: minimize   # must match optimized_metric
    study_name: objectworld_search
    # null: in memory. hydra.sweeper.storage=sqlite:///outputs/optuna.db persists and resumes it.
    storage: null
    n_trials: 30
    n_jobs: 1             # trials asked for at once and handed to the launcher as one batch
    max_failure_rate: 0.0
    sampler:
      seed: ${seed}
      n_startup_trials: 10
    params:
      optim.lr: tag(log, interval(1e-3, 5e-2))
      optim.weight_decay: choice(0.0, 1e-3, 1e-2, 1e-1)
      model.hidden: choice(16, 32, 64)
      model.depth: choice(1, 2, 3)
      trainer.batch_maps: choice(4, 8)   # ObjectWorld has 8 training maps
