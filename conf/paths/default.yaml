# Relative paths are resolved against the project root (the folder holding conf/ and data/).
output_dir: outputs
run_dir: null         # null: Hydra's run directory. Set it to resume a run or for torchrun.
