# Where runs go when hydra.run.dir is not given: <output_dir>/train/<experiment>/seed<seed>_<time>,
# relative to the current directory (every path a user types is; docs/training.md).
output_dir: outputs
