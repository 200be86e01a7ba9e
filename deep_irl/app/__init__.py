"""The app layer: deep-irl's commands (Hydra entry points) and the same runs from Python.

``train`` (``deep-irl-train``), ``evaluate`` (``deep-irl-eval``), ``export`` (``deep-irl-export``),
``costmap`` (``deep-irl-costmap``); ``common`` holds what they share (the path rule, device,
splits, problems, loading a trained model), ``config`` the checks of composed configs, ``sweeps``
the multirun summary. Only this layer knows about Hydra, configs and paths.

From Python: ``deep_irl.train(overrides, run_dir)`` (:func:`deep_irl.app.train.train`).
"""
