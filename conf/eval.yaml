# deep-irl-eval: evaluate a checkpoint (a run directory or a .safetensors file) on a split.
ckpt: ???
split: test        # train | val | test (the run's own split) | all (every map of the dataset)
data_path: null    # evaluate on another dataset file with the same feature channels
batch_maps: 32
device: cpu
out: null          # where to write the metrics JSON (default: <run dir>/eval_<split>.json)
hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
