"""BinaryWorld (Wulfmeier, Ondruska and Posner 2015): a reward that counts blue cells around a cell.

Each cell of an N x N map is blue with probability ``p_blue`` (0.5). Features (9 binary channels):
the colours of the 3 x 3 neighbourhood, channel ``blue_<dr>_<dc>`` holding 1 when the cell at
offset (dr, dc) is blue, offsets in row-major order (dr, dc in -1, 0, +1; dr = +1 is one row down).
Neighbours off the map count as not blue (0).

True reward per cell: +1 if exactly 4 of the 9 are blue, -1 if exactly 5, else 0 -- a function no
linear model of the features represents. Dynamics and experts as ObjectWorld
(:mod:`deep_irl.data.experts`).
"""

from __future__ import annotations

import numpy as np

from deep_irl.data.experts import ExpertWorld, expert_dataset
from deep_irl.data.grid import GridDataset

OFFSETS: tuple[tuple[int, int], ...] = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1))


def binaryworld_feature_names() -> list[str]:
    """Channel names ``blue_<dr>_<dc>`` in :data:`OFFSETS` order (e.g. ``blue_-1_+1``: up-right)."""
    return [f"blue_{dr:+d}_{dc:+d}".replace("+0", "0") for dr, dc in OFFSETS]


def sample_colours(size: int, rng: np.random.Generator, p_blue: float = 0.5) -> np.ndarray:
    """A random colour grid: bool (size, size), True = blue."""
    return rng.random((size, size)) < p_blue


def binaryworld_features(blue: np.ndarray) -> np.ndarray:
    """The 3 x 3 neighbourhood colours (9, H, W) float32 of a bool colour grid (H, W)."""
    blue = np.asarray(blue, dtype=bool)
    H, W = blue.shape
    padded = np.pad(blue, 1, constant_values=False)
    return np.stack([padded[1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in OFFSETS]).astype(
        np.float32
    )


def binaryworld_reward(features: np.ndarray) -> np.ndarray:
    """True reward (..., H, W) from features (..., 9, H, W): +1 for exactly 4 blue, -1 for 5, else 0."""
    n_blue = np.rint(np.asarray(features).sum(-3)).astype(np.int64)
    return np.select([n_blue == 4, n_blue == 5], [1.0, -1.0], 0.0).astype(np.float32)


def make_binaryworld(world: ExpertWorld = ExpertWorld(), *, p_blue: float = 0.5) -> GridDataset:
    """``world.n_maps`` random BinaryWorld maps with their true reward and greedy-expert
    demonstrations."""
    rng = np.random.default_rng(world.seed)
    features = np.stack(
        [binaryworld_features(sample_colours(world.size, rng, p_blue)) for _ in range(world.n_maps)]
    )
    reward = binaryworld_reward(features)
    meta = world.meta(
        "binaryworld",
        "Wulfmeier, Ondruska, Posner 2015 (Maximum Entropy Deep IRL), BinaryWorld",
        p_blue=p_blue,
    )
    return expert_dataset(features, binaryworld_feature_names(), reward, world, rng, meta, ["1"] * 9)
