# deep-irl-export: a checkpoint (run directory or .safetensors) -> an export folder.
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - _self_
ckpt: ???          # a run directory (relative to the current directory) or its .safetensors
out: null          # default: <run dir>/export
opset: null        # ONNX opset (null: 18, IR 8; read by ONNX Runtime 1.16.3 and newer, tested); the file declares the lowest IR version the opset allows
hydra:
  run:
    dir: .
  output_subdir: null
