"""deep-irl: Deep Maximum-Entropy Inverse Reinforcement Learning for mobile navigation.

Data flows mdp -> planning -> rewards -> data -> training -> eval -> export -> app; this package
root only forwards the two calls most users need, without importing the layers up front:

    import deep_irl
    result = deep_irl.train(["experiment=objectworld", "trainer.steps=50"], run_dir="runs/ow")
    model = deep_irl.load_reward_model("runs/ow/export")
"""

__version__ = "0.1.0"


def train(overrides=(), run_dir=None, config_dir=None):
    """Run ``deep-irl-train OVERRIDES`` in this process; see :func:`deep_irl.app.train.train`."""
    from deep_irl.app.train import train as _train

    return _train(overrides, run_dir, config_dir)


def load_reward_model(path, providers=None):
    """Load an exported reward model (folder with reward.onnx, or the file) for inference with
    onnxruntime; see :class:`deep_irl.export.loader.RewardModel`."""
    from deep_irl.export.loader import load_reward_model as _load

    return _load(path, providers)
