"""The planner benchmark's map families, shared by ``scripts/bench_planner.py`` and the dense
reference tests (so the maps that are timed are the maps that are checked).

* ``open``: no obstacles, reward -(0.05 + U[0, 1)), uniform start over the passable cells.
* ``obstacles``: 8% of the cells under random rectangles, reward -(0.1 + U[0, 1)), centre start.
* ``scale3``: no obstacles, reward 3 * -(0.05 + U[0, 1)) (a wider value spread), corner start.
"""

from __future__ import annotations

import numpy as np
import torch

FAMILIES = ("open", "obstacles", "scale3")


def rectangles(rng: np.random.Generator, n: int, share: float) -> np.ndarray:
    """bool (n, n) passable map with about ``share`` of the cells under random rectangles
    (the centre cell kept free)."""
    passable = np.ones((n, n), dtype=bool)
    covered = 0
    while covered < share * n * n:
        h, w = rng.integers(1, max(2, n // 8) + 1, size=2)
        r, c = rng.integers(0, n - h + 1), rng.integers(0, n - w + 1)
        passable[r : r + h, c : c + w] = False
        covered = (~passable).sum()
    passable[n // 2, n // 2] = True
    return passable


def benchmark_maps(
    family: str, n: int, batch: int, seed: int = 0, obstacle_share: float = 0.08, dtype=torch.float32
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """passable (B, N, N) bool, reward (B, N, N) and start (B, N, N) (each map's start sums to 1)."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    rng = np.random.default_rng(seed)
    if family == "obstacles":
        passable = np.stack([rectangles(rng, n, obstacle_share) for _ in range(batch)])
        reward = -(0.1 + rng.random((batch, n, n)))
    else:
        passable = np.ones((batch, n, n), dtype=bool)
        reward = -(0.05 + rng.random((batch, n, n)))
        if family == "scale3":
            reward = 3.0 * reward
    start = np.zeros((batch, n, n))
    if family == "open":
        start[:] = passable / passable[0].sum()
    elif family == "obstacles":
        start[:, n // 2, n // 2] = 1.0
    else:
        start[:, 0, 0] = 1.0
    as_t = lambda x: torch.from_numpy(np.ascontiguousarray(x)).to(dtype)  # noqa: E731
    return torch.from_numpy(passable), as_t(reward), as_t(start)
