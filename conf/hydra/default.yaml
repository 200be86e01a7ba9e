# Run directories carry experiment, seed and time (CleanRL-style names).
run:
  dir: ${paths.output_dir}/${task_name}/${experiment_name}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.output_dir}/multirun/${task_name}/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
