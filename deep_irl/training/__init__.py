"""Fitting a reward network: the Deep MaxEnt loop (``loop``), the apprenticeship baseline,
checkpoints, TensorBoard logging and data-parallel training. Plain arguments; no configs or paths."""
