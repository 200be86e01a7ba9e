"""Random small problems for tests and property checks (numpy, reproducible from a seed)."""

from __future__ import annotations

import numpy as np


def random_grid(
    rng: np.random.Generator, height: int = 4, width: int = 5, wall_prob: float = 0.25, goal_prob: float = 0.0
) -> tuple[np.ndarray, np.ndarray | None]:
    """A random passable mask with at least one passable cell, and optional goal cells."""
    passable = rng.random((height, width)) > wall_prob
    passable.flat[rng.integers(passable.size)] = True
    goals = None
    if goal_prob > 0:
        goals = (rng.random((height, width)) < goal_prob) & passable
    return passable, goals


def random_lattice(
    rng: np.random.Generator,
    n_states: int = 7,
    n_actions: int = 3,
    n_outcomes: int = 1,
    terminal_prob: float = 0.2,
    unavailable_prob: float = 0.2,
) -> dict:
    """A random lattice: next_state (S, A[, K]), prob, available, terminal (numpy)."""
    shape = (n_states, n_actions) if n_outcomes == 1 else (n_states, n_actions, n_outcomes)
    nxt = rng.integers(0, n_states, size=shape)
    prob = None
    if n_outcomes > 1:
        prob = rng.random(shape) + 0.05
        prob /= prob.sum(-1, keepdims=True)
    terminal = rng.random(n_states) < terminal_prob
    available = rng.random((n_states, n_actions)) > unavailable_prob
    available[np.arange(n_states), rng.integers(0, n_actions, n_states)] = True
    return {"next_state": nxt, "prob": prob, "available": available, "terminal": terminal}


def lattice_mdp(lat: dict, batch_size: int | None = None):
    """The :class:`~deep_irl.mdp.TabularMDP` of a :func:`random_lattice` dict (torch tensors)."""
    import torch

    from deep_irl.mdp import TabularMDP

    as_t = lambda k: None if lat[k] is None else torch.from_numpy(lat[k])  # noqa: E731
    return TabularMDP(
        as_t("next_state"), as_t("prob"), as_t("available"), as_t("terminal"), batch_size=batch_size
    )
