# deep-irl-export: a checkpoint (run directory or .safetensors) -> an export folder.
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
ckpt: ???          # a run directory (relative to the current directory) or its .safetensors
out: null          # default: <run dir>/export
data_path: null    # the run's training dataset, if it has moved since training (default: the run's data.path)
opset: null        # ONNX opset (null: 18, IR 8; read by ONNX Runtime 1.16.3 and newer, tested); the file declares the lowest IR version the opset allows
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-export
    header: |
      deep-irl-export: a trained run -> an export folder for planners: reward.onnx, weights, config, model card (docs/training.md).
        deep-irl-export ckpt=runs/site
