# deep-irl-export: a checkpoint (run directory or .safetensors) -> an export folder.
ckpt: ???
out: null          # default: <run dir>/export
opset: null        # ONNX opset (null: the exporter's default)
hydra:
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
