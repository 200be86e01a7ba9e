# deep-irl-eval: evaluate a checkpoint (a run directory or a .safetensors file) on a split.
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - _self_
ckpt: ???
split: test        # train | val | test (the run's own split) | all (every map of the dataset)
data_path: null    # evaluate on another dataset file with the same feature channels (relative to the current directory)
batch_maps: 32
device: cpu
out: null          # where to write the metrics JSON (default: <run dir>/eval_<split>.json)
hydra:
  run:
    dir: .
  output_subdir: null
driving:            # lattice (highway) runs: closed-loop driving in highway-env
  episodes: 50      # 0: skip
  seed: 1000        # episodes use seeds seed .. seed + episodes - 1 (collection used 0..19)
  baselines: [expert, idle, random]
  record: true      # one episode of the learned policy as a TensorBoard video
