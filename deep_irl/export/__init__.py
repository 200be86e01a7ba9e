"""Exports of learned rewards for planners, as a library (no Hydra):

- :func:`export_model` (:mod:`deep_irl.export.onnx_model`): a trained model and its dataset ->
  ``reward.onnx`` + safetensors weights + config + model card;
- :func:`load_reward_model` (:mod:`deep_irl.export.loader`): an export -> a ``RewardModel`` that
  runs with onnxruntime only;
- cost maps for Nav2 and other grid planners: :mod:`deep_irl.export.costmap`.

The names are resolved on first use, so loading an export does not import torch.
"""

_NAMES = {
    "export_model": "onnx_model",
    "ExportError": "onnx_model",
    "load_reward_model": "loader",
    "RewardModel": "loader",
    "FeatureMismatchError": "loader",
    "ModelFileError": "loader",
    "ModelOutputError": "loader",
}
__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name not in _NAMES:
        raise AttributeError(f"module 'deep_irl.export' has no attribute {name!r}")
    from importlib import import_module

    return getattr(import_module(f"deep_irl.export.{_NAMES[name]}"), name)
