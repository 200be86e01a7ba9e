# Run directories carry experiment, seed and time (CleanRL-style names), under the current directory.
# Give one with hydra.run.dir=DIR: everything of the run lands there (resume with the same DIR).
run:
  dir: ${paths.output_dir}/${task_name}/${experiment_name}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.output_dir}/multirun/${task_name}/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
# After every multirun (-m; any launcher or sweeper): summary.md and summary.json in the sweep dir,
# one row per job with its overrides and metrics (deep_irl/app/sweeps.py, docs/training.md (Sweeps)).
callbacks:
  sweep_summary:
    _target_: deep_irl.app.sweeps.SweepSummary
    metric: null      # null: ${optimized_metric}; picks the best job
    direction: null   # null: the Optuna sweeper's direction, else guessed from the metric's name
    columns: null     # metric keys of the table; null: every val/* and test/* float metric
