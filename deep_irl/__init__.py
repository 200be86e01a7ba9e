"""deep-irl: Deep Maximum-Entropy Inverse Reinforcement Learning for mobile navigation.

Data flows mdp -> planning -> rewards -> data -> training -> evaluation -> export.
"""

__version__ = "0.1.0"


def load_reward_model(path, providers=None):
    """Load an exported reward model (folder with reward.onnx, or the file) for inference with
    onnxruntime; see :class:`deep_irl.export.loader.RewardModel`."""
    from deep_irl.export.loader import load_reward_model as _load

    return _load(path, providers)
