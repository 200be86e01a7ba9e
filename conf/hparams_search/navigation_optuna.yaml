# @package _global_
# Optuna (TPE) search for the navigation experiment, selected on the validation maps.
#   deep-irl-train hparams_search=navigation_optuna                  # 30 trials, one after another
#   deep-irl-train hparams_search=navigation_optuna hydra/launcher=joblib \
#       hydra.sweeper.n_jobs=4 hydra.launcher.n_jobs=4               # 4 trials at a time on this machine
#   deep-irl-train hparams_search=navigation_optuna hydra/launcher=slurm hydra.sweeper.n_jobs=16
# Needs the `sweeps` extra (pip install -e '.[sweeps]'). See docs/training.md (Sweeps).
defaults:
  - override /experiment: navigation
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

# What main() returns to the sweeper: the mean negative log-likelihood of the validation maps'
# demonstrations under the learned reward's MaxEnt policy (lower is better). The test maps are not
# looked at by the search; report test/* of the chosen trial. Alternative: val/success_rate with
# direction: maximize (coarser: a handful of validation maps).
optimized_metric: val/nll

hydra:
  mode: MULTIRUN          # a search is always a multirun, with or without -m
  sweeper:
    direction: minimize   # must match optimized_metric
    study_name: navigation_search
    # null keeps the study in memory (lost when the sweep ends). A database persists it: a search
    # can then be resumed or extended, and several sweeps (e.g. Slurm jobs) can share it:
    #   hydra.sweeper.storage=sqlite:///outputs/optuna.db   (the folder must exist)
    storage: null
    n_trials: 30          # trials in all (with a database: this sweep's trials, added to the study)
    n_jobs: 1             # trials asked for at once and handed to the launcher as one batch
    max_failure_rate: 0.0 # a batch with more failed trials than this fraction stops the search
    sampler:
      seed: ${seed}       # the same seed proposes the same trials
      n_startup_trials: 10  # random trials before TPE starts modelling
    # Hydra's sweep syntax: interval(a, b) is uniform over [a, b], tag(log, ...) log-uniform,
    # choice(...) categorical. Keys must exist in the composed config (model.depth: cell_mlp).
    params:
      optim.lr: tag(log, interval(1e-3, 3e-2))
      optim.weight_decay: choice(0.0, 1e-4, 1e-3, 1e-2)
      model.hidden: choice(16, 32, 64)
      model.depth: choice(1, 2, 3)
      trainer.batch_maps: choice(8, 16)
