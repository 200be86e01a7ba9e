"""ObjectWorld (Levine, Popovic and Koltun 2011): rewards defined by distances to coloured objects.

Each cell of an N x N map holds an object with probability ``p_object``; an object has an inner
and an outer colour, each drawn uniformly out of ``n_colours``. Features (2 * n_colours channels,
in this order): the Euclidean distance in cells from the cell's centre to the nearest object of
inner colour 0, 1, ..., then of outer colour 0, 1, ... (0 on the object's own cell). A colour that
no object on the map carries gets the cap ``sqrt((H - 1)^2 + (W - 1)^2)`` (the map diagonal, the
largest distance two cells can have), so features are always finite.

True reward per cell ("within" means distance <= threshold):

* +1 within 3 of inner colour 0 AND within 2 of outer colour 1;
* -1 within 3 of inner colour 0 only;
* 0 otherwise.

The features are a non-linear (thresholded, conjunctive) function away from the reward, which is
what makes the world a benchmark for deep reward models. Dynamics and experts:
:mod:`deep_irl.data.experts` (stay + 4 moves, ``invalid="stay"``, slip 0.3, gamma 0.9).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from deep_irl.data.experts import ExpertWorld, expert_dataset
from deep_irl.data.grid import GridDataset

INNER_RADIUS = 3.0
OUTER_RADIUS = 2.0


def objectworld_feature_names(n_colours: int = 2) -> list[str]:
    """Channel names: ``dist_inner_<c>`` for each colour, then ``dist_outer_<c>``."""
    return [f"dist_inner_{c}" for c in range(n_colours)] + [f"dist_outer_{c}" for c in range(n_colours)]


def distance_cap(shape: tuple[int, int]) -> float:
    """The distance feature of a colour absent from the map: the map diagonal in cells."""
    H, W = shape
    return float(np.hypot(H - 1, W - 1))


def distance_to(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance in cells from every cell to the nearest True cell of ``mask`` (H, W);
    the :func:`distance_cap` everywhere when ``mask`` has no True cell."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return np.full(mask.shape, distance_cap(mask.shape))
    return distance_transform_edt(~mask)


def sample_objects(
    size: int, rng: np.random.Generator, p_object: float = 0.05, n_colours: int = 2
) -> np.ndarray:
    """Random objects as an int (K, 4) array of (row, col, inner colour, outer colour), at most one per
    cell, each cell occupied with probability ``p_object``."""
    occupied = rng.random((size, size)) < p_object
    rows, cols = np.nonzero(occupied)
    colours = rng.integers(0, n_colours, size=(rows.size, 2))
    return np.column_stack([rows, cols, colours]).astype(np.int64)


def objectworld_features(objects: np.ndarray, shape: tuple[int, int], n_colours: int = 2) -> np.ndarray:
    """Distance features (2 * n_colours, H, W) float32 of an object list (K, 4) (row, col, inner, outer).

    Several objects may share a cell; every one of them counts.
    """
    objects = np.asarray(objects, dtype=np.int64).reshape(-1, 4)
    H, W = shape
    out = np.empty((2 * n_colours, H, W), dtype=np.float32)
    for part in range(2):  # 0: inner colour, 1: outer colour
        for c in range(n_colours):
            mask = np.zeros((H, W), dtype=bool)
            sel = objects[objects[:, 2 + part] == c]
            mask[sel[:, 0], sel[:, 1]] = True
            out[part * n_colours + c] = distance_to(mask)
    return out


def objectworld_reward(
    features: np.ndarray,
    n_colours: int = 2,
    inner_radius: float = INNER_RADIUS,
    outer_radius: float = OUTER_RADIUS,
) -> np.ndarray:
    """True reward (..., H, W) from features (..., 2 * n_colours, H, W): +1 within ``inner_radius`` of
    inner colour 0 and within ``outer_radius`` of outer colour 1, -1 within ``inner_radius`` of
    inner colour 0 only, else 0."""
    features = np.asarray(features)
    near_inner0 = features[..., 0, :, :] <= inner_radius
    near_outer1 = features[..., n_colours + 1, :, :] <= outer_radius
    return np.where(near_inner0, np.where(near_outer1, 1.0, -1.0), 0.0).astype(np.float32)


def make_objectworld(
    world: ExpertWorld = ExpertWorld(), *, p_object: float = 0.05, n_colours: int = 2
) -> GridDataset:
    """``world.n_maps`` random ObjectWorld maps with their true reward and greedy-expert
    demonstrations."""
    if n_colours < 2:
        raise ValueError(
            "make_objectworld: the reward needs inner colour 0 and outer colour 1 (n_colours >= 2)"
        )
    size = world.size
    rng = np.random.default_rng(world.seed)
    object_lists = [sample_objects(size, rng, p_object, n_colours) for _ in range(world.n_maps)]
    features = np.stack([objectworld_features(o, (size, size), n_colours) for o in object_lists])
    reward = objectworld_reward(features, n_colours)
    meta = world.meta(
        "objectworld",
        "Levine, Popovic, Koltun 2011 (GPIRL), ObjectWorld",
        p_object=p_object,
        n_colours=n_colours,
        inner_radius=INNER_RADIUS,
        outer_radius=OUTER_RADIUS,
        distance_cap=distance_cap((size, size)),
    )
    meta["n_objects"] = [int(len(o)) for o in object_lists]
    names = objectworld_feature_names(n_colours)
    return expert_dataset(features, names, reward, world, rng, meta, ["cell"] * (2 * n_colours))
