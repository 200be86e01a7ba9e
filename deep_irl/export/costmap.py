"""Cost maps from learned rewards: the convention, the files, a reader and a planner.

Convention (docs/nav2.md):

* ``cost = floor + scale * (offset - reward)`` on passable cells, with ``offset`` the largest
  passable reward by default, ``scale = 1`` and ``floor = 0``: the best cell costs ``floor``
  and every cost is >= 0. Impassable cells cost ``inf``. :func:`reward_to_cost` returns the numbers
  used. Since the planner (:func:`deep_irl.planning.search.least_cost_path_on_costs`) sums the costs of the visited
  cells, a least-cost path maximises ``sum(reward - offset)`` along the path: the shift adds a
  per-step penalty of ``offset`` (plus ``floor / scale``) to the reward.
* Files of a cost map ``STEM``: ``STEM.npy`` (float32 (H, W), row 0 = top of the map,
  impassable = ``inf``; exact), ``STEM.pgm`` (8-bit) + ``STEM.yaml`` (a Nav2 map_server map,
  ``mode: scale``): the cost is quantised to the occupancy values 0..98 (``value =
  rint(98 * min(cost, cost_max) / cost_max)``) and impassable cells get 100 (black pixel); 99 is
  never written, since Nav2 (since late 2025) reads 99 as the inscribed cost (253). Higher
  cost = darker pixel; the YAML's thresholds are chosen so that Nav2's scale rule gives back
  exactly these values (:func:`value_pixels`). The YAML states the scaling in comments and in a
  ``deep_irl`` block (ignored by map_server) that :func:`load_costmap` reads.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from deep_irl.io.ros_map import (
    RosMapError,
    cell_to_world,
    load_ros_map,
    read_map_yaml,
    world_to_cell,
)
from deep_irl.planning.search import least_cost_path_on_costs, path_cost

COSTMAP_FORMAT = "deep_irl.costmap/1"
LEVELS = 98  # passable costs -> occupancy values 0..LEVELS; 100 = impassable (Nav2 reads 99 as inscribed)
LETHAL = 100
FREE_THRESH = 0.001
OCCUPIED_THRESH = 0.999


# ---------------------------------------------------------------------- reward -> cost
def reward_to_cost(
    reward: np.ndarray,
    passable: np.ndarray,
    scale: float = 1.0,
    offset: float | None = None,
    floor: float = 0.0,
) -> tuple[np.ndarray, dict]:
    """``cost = floor + scale * (offset - reward)`` on passable cells, ``inf`` elsewhere.

    ``offset`` defaults to the largest passable reward, so the best cell costs ``floor``. Returns
    ``(cost float64 (H, W), info)`` with the formula and the numbers used (for a model card).
    Raises ValueError if a passable reward is not finite, if ``scale <= 0`` or ``floor < 0``, or if
    a given ``offset`` is below a passable reward (that would make a cost negative).
    """
    reward = np.asarray(reward, dtype=np.float64)
    passable = np.asarray(passable, dtype=bool)
    if reward.shape != passable.shape or reward.ndim != 2:
        raise ValueError(f"reward {reward.shape} and passable {passable.shape} must be the same (H, W)")
    if not passable.any():
        raise ValueError("the map has no passable cell")
    r = reward[passable]
    if not np.all(np.isfinite(r)):
        raise ValueError("rewards of passable cells must be finite")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale}")
    if not (math.isfinite(floor) and floor >= 0):
        raise ValueError(f"floor must be >= 0, got {floor}")
    r_max = float(r.max())
    if offset is None:
        offset = r_max
    elif offset < r_max:
        raise ValueError(f"offset {offset} is below the largest passable reward {r_max}: costs would be < 0")
    cost = np.full(reward.shape, np.inf)
    cost[passable] = floor + scale * (offset - r)
    info = {
        "formula": "cost = floor + scale * (offset - reward); impassable cells: inf",
        "offset": float(offset),
        "scale": float(scale),
        "floor": float(floor),
        "reward_min": float(r.min()),
        "reward_max": r_max,
        "cost_min": float(cost[passable].min()),
        "cost_max": float(cost[passable].max()),
    }
    return cost, info


# ---------------------------------------------------------------------- the cost-map object
@dataclass
class CostMap:
    """A cost map: ``cost`` float64 (H, W) (row 0 = top of the map, ``inf`` = impassable),
    ``resolution`` metres per cell, ``origin`` world (x, y) of the lower-left corner, ``meta``."""

    cost: np.ndarray
    resolution: float = 1.0
    origin: tuple[float, float] = (0.0, 0.0)
    meta: dict = field(default_factory=dict)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        self.cost = np.asarray(self.cost, dtype=np.float64)
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        check_cost(self.cost, self.source)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.cost.shape)  # type: ignore[return-value]

    @property
    def passable(self) -> np.ndarray:
        return np.isfinite(self.cost)

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        return world_to_cell(x, y, self.resolution, self.origin, self.shape)

    def cell_to_world(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        return cell_to_world(row, col, self.resolution, self.origin, self.shape)

    def save(self, stem: str | os.PathLike, **kwargs) -> dict:
        """Write ``STEM.npy``, ``STEM.pgm`` and ``STEM.yaml`` (see :func:`save_costmap`)."""
        return save_costmap(stem, self.cost, self.resolution, self.origin, **kwargs)


def check_cost(cost: np.ndarray, name: str = "cost map") -> None:
    """Raise RosMapError unless ``cost`` is (H, W) with finite costs >= 0 or +inf (impassable)."""
    if cost.ndim != 2 or cost.size == 0:
        raise RosMapError(f"{name}: a cost map must be a non-empty (H, W) array, got shape {cost.shape}.")
    if np.any(np.isnan(cost)) or np.any(cost < 0) or np.any(np.isneginf(cost)):
        raise RosMapError(
            f"{name}: costs must be >= 0 (impassable: +inf); found NaN or negative values. "
            "Convert rewards with reward_to_cost()."
        )


# ---------------------------------------------------------------------- encoding
def value_pixels(free_thresh: float = FREE_THRESH, occupied_thresh: float = OCCUPIED_THRESH) -> np.ndarray:
    """uint8 (101,): the grey pixel written for each occupancy value 0..100 (negate 0, scale mode).

    ``v(m) = 255 - round(255 * (free_thresh + m / 100 * (occupied_thresh - free_thresh)))`` for
    m < 100 and ``v(100) = 0``; Nav2's scale rule (``occ = 1 - v / 255``; 0 below free_thresh, 100
    above occupied_thresh, else ``rint((occ - free) / (occupied - free) * 100)``) maps ``v(m)`` back
    to m (checked in the tests).
    """
    m = np.arange(LETHAL + 1, dtype=np.float64)
    occ = free_thresh + m / 100.0 * (occupied_thresh - free_thresh)
    v = 255 - np.floor(255.0 * occ + 0.5)
    v[LETHAL] = 0
    return v.astype(np.uint8)


def cost_to_values(
    cost: np.ndarray, cost_max: float | None = None, levels: int = LEVELS
) -> tuple[np.ndarray, float]:
    """Quantise costs to occupancy values: ``rint(levels * min(cost, cost_max) / cost_max)`` on
    passable cells (0..levels), 100 on impassable ones. ``cost_max`` defaults to the largest finite
    cost. Returns ``(values int16 (H, W), cost_max)``."""
    if not 1 <= levels <= LEVELS:
        raise ValueError(f"levels must be in 1..{LEVELS}, got {levels}")
    passable = np.isfinite(cost)
    finite = cost[passable]
    if cost_max is None:
        cost_max = float(finite.max()) if finite.size else 1.0
    if not (math.isfinite(cost_max) and cost_max >= 0):
        raise ValueError(f"cost_max must be a finite number >= 0, got {cost_max}")
    values = np.full(cost.shape, LETHAL, dtype=np.int16)
    if cost_max > 0:
        values[passable] = np.rint(levels * np.minimum(finite, cost_max) / cost_max).astype(np.int16)
    else:
        values[passable] = 0
    return values, float(cost_max)


def save_costmap_npy(path: str | os.PathLike, cost: np.ndarray) -> Path:
    """Write the exact cost map: float32 (H, W), impassable = inf."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.asarray(cost, dtype=np.float32), allow_pickle=False)
    return path


def save_costmap(
    stem: str | os.PathLike,
    cost: np.ndarray,
    resolution: float = 1.0,
    origin: Sequence[float] = (0.0, 0.0),
    scaling: Mapping | None = None,
    cost_max: float | None = None,
    levels: int = LEVELS,
    write_npy: bool = True,
) -> dict:
    """Write ``STEM.npy`` (exact, float32, inf = impassable), ``STEM.pgm`` and ``STEM.yaml`` (a Nav2
    map_server map in scale mode, see the module docstring).

    ``scaling`` is the info dict of :func:`reward_to_cost` (stated in the YAML). Returns a dict
    describing the files and the encoding (for a model card).
    """
    cost = np.asarray(cost, dtype=np.float64)
    stem = Path(stem)
    if stem.suffix in (".yaml", ".pgm", ".npy"):
        stem = stem.with_suffix("")
    check_cost(cost, str(stem))
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be > 0, got {resolution}")
    stem.parent.mkdir(parents=True, exist_ok=True)
    values, cost_max = cost_to_values(cost, cost_max, levels)
    pixels = value_pixels()[values]
    pgm, yml, npy = stem.with_suffix(".pgm"), stem.with_suffix(".yaml"), stem.with_suffix(".npy")
    Image.fromarray(pixels.astype(np.uint8)).save(pgm)
    if write_npy:
        save_costmap_npy(npy, cost)
    ox, oy = float(origin[0]), float(origin[1])
    step = cost_max / levels
    info = {
        "format": COSTMAP_FORMAT,
        "files": {"yaml": str(yml), "pgm": str(pgm), "npy": str(npy) if write_npy else None},
        "shape": [int(cost.shape[0]), int(cost.shape[1])],
        "resolution": float(resolution),
        "origin": [ox, oy, 0.0],
        "encoding": {
            "map_server_mode": "scale",
            "negate": 0,
            "free_thresh": FREE_THRESH,
            "occupied_thresh": OCCUPIED_THRESH,
            "levels": int(levels),
            "cost_max": cost_max,
            "value_to_cost": f"cost = value / {levels} * cost_max for value 0..{levels}; value 100: impassable",
            "quantisation_step": step,
            "pixel_of_value": "v = 255 - round(255 * (free_thresh + value / 100 * (occupied_thresh - "
            "free_thresh))); v = 0 (black) for 100",
            "npy_impassable": "inf",
        },
        "reward_to_cost": _plain(dict(scaling)) if scaling is not None else None,
    }
    block = {
        "format": COSTMAP_FORMAT,
        "cost_npy": npy.name if write_npy else None,
        "levels": int(levels),
        "cost_max": cost_max,
        "reward_to_cost": info["reward_to_cost"],
    }
    lines = [
        "# deep-irl cost map, a Nav2 map_server map (mode: scale, negate: 0).",
        f"# Occupancy value m of a cell: 0..{levels} passable, cost = m / {levels} * cost_max "
        f"(cost_max = {cost_max!r}, step {step:.6g});",
        "#   m = 100 (black pixel): impassable. Higher cost = darker pixel.",
        "# Pixel v of value m: v = 255 - round(255 * (free_thresh + m / 100 * (occupied_thresh - free_thresh)));",
        "#   map_server's scale rule turns v back into m exactly.",
    ]
    if scaling is not None:
        lines.append(f"# Reward -> cost: {scaling.get('formula', 'see deep_irl.reward_to_cost')}")
        lines.append(
            "#   " + ", ".join(f"{k} = {scaling[k]!r}" for k in ("offset", "scale", "floor") if k in scaling)
        )
    lines.append(f"# Exact float32 costs (inf = impassable): {npy.name if write_npy else 'not written'}.")
    lines += [
        "# Nav2: set the costmap's (not the static layer's) trinary_costmap: false for graded costs;",
        "#   publish this map on its own topic (static_layer.map_topic), apart from AMCL's /map.",
    ]
    lines += [
        f"image: {pgm.name}",
        "mode: scale",
        f"resolution: {float(resolution)!r}",
        f"origin: [{ox!r}, {oy!r}, 0.0]",
        "negate: 0",
        f"occupied_thresh: {OCCUPIED_THRESH!r}",
        f"free_thresh: {FREE_THRESH!r}",
    ]
    text = "\n".join(lines) + "\n" + yaml.safe_dump({"deep_irl": block}, sort_keys=False)
    yml.write_text(text, encoding="utf-8")
    return info


# ---------------------------------------------------------------------- reading
def load_costmap(path: str | os.PathLike, prefer_npy: bool = True) -> CostMap:
    """Read a cost map: ``STEM.npy`` (georeferenced by a ``STEM.yaml`` beside it, if any; else
    resolution 1, origin (0, 0)) or a map YAML. For a YAML written by :func:`save_costmap` the
    exact ``.npy`` is used when present (``prefer_npy``), else the image is decoded (Nav2 rules)
    and ``cost = value / levels * cost_max``. Any other map_server YAML is read as
    ``cost = occupancy value`` (0..99), impassable where the value is 100 or unknown."""
    name = os.fspath(path)
    if name.endswith(".npy"):
        cost = _load_npy(name)
        side = os.path.splitext(name)[0] + ".yaml"
        if os.path.isfile(side):
            params = read_map_yaml(side)
            block = params["extra"].get("deep_irl") or {}
            _check_image_size(cost, name, params["image"], side)
            return CostMap(
                cost,
                params["resolution"],
                params["origin"][:2],
                meta={"yaml": side, **_block_meta(block)},
                source=name,
            )
        return CostMap(cost, meta={"georeference": "none (resolution 1, origin 0)"}, source=name)
    params = read_map_yaml(name)
    block = params["extra"].get("deep_irl")
    meta = {"yaml": name, **_block_meta(block or {})}
    if isinstance(block, Mapping):
        npy = block.get("cost_npy")
        if npy:
            npy = npy if os.path.isabs(npy) else os.path.join(os.path.dirname(os.path.abspath(name)), npy)
        if prefer_npy and npy and os.path.isfile(npy):
            cost = _load_npy(npy)
            _check_image_size(cost, npy, params["image"], name)
            return CostMap(cost, params["resolution"], params["origin"][:2], meta=meta, source=name)
        ros = load_ros_map(name)
        levels = int(block.get("levels", LEVELS))
        cost_max = float(block.get("cost_max", 1.0))
        occ = ros.occupancy.astype(np.float64)
        cost = np.where((occ >= 0) & (occ <= levels), occ / levels * cost_max, np.inf)
        meta["decoded_from_image"] = True
        return CostMap(cost, ros.resolution, ros.origin[:2], meta=meta, source=name)
    ros = load_ros_map(name)
    occ = ros.occupancy.astype(np.float64)
    cost = np.where((occ >= 0) & (occ < LETHAL), occ, np.inf)
    meta["decoded_from_image"] = True
    meta["cost"] = "occupancy value (0..99); 100 and unknown impassable"
    return CostMap(cost, ros.resolution, ros.origin[:2], meta=meta, source=name)


def _plain(obj):
    """JSON/YAML-safe copy (numpy scalars -> Python numbers, unknown objects -> str)."""
    import json

    def default(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        return str(o)

    return json.loads(json.dumps(obj, default=default))


def _check_image_size(cost: np.ndarray, npy: str, image: str, yaml_name: str) -> None:
    if not os.path.isfile(image):
        return
    with Image.open(image) as im:
        size = (im.height, im.width)
    if cost.shape != size:
        raise RosMapError(
            f"{npy}: cost array is {cost.shape} but the image {image} named by {yaml_name} is "
            f"{size}. Re-write the cost map with save_costmap()."
        )


def _block_meta(block: Mapping) -> dict:
    return {k: block[k] for k in ("format", "levels", "cost_max", "reward_to_cost") if k in block}


def _load_npy(name: str) -> np.ndarray:
    if not os.path.isfile(name):
        raise RosMapError(
            f"{name}: no such cost-map file. Check the path or re-write it with save_costmap()."
        )
    try:
        arr = np.load(name, allow_pickle=False)
    except Exception as e:
        raise RosMapError(
            f"{name}: not a readable .npy cost map ({e}). Re-write it with save_costmap()."
        ) from e
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.floating):
        raise RosMapError(
            f"{name}: a cost map must be a float (H, W) array, got {arr.dtype} {arr.shape}. "
            "Re-write it with save_costmap()."
        )
    arr = arr.astype(np.float64)
    check_cost(arr, name)
    return arr


# ---------------------------------------------------------------------- planning
def plan_on_costmap(
    costmap: CostMap | np.ndarray,
    start: Sequence[float],
    goal: Sequence[float],
    connectivity: int = 8,
    world: bool = False,
) -> np.ndarray | None:
    """The least-cost path (L, 2) of (row, col) cells from ``start`` to ``goal`` (cells, or world
    (x, y) metres with ``world``), or None when the goal is unreachable. The path cost is the sum of
    the visited cells' costs, start and goal included (:func:`deep_irl.planning.search.least_cost_path_on_costs`);
    impassable (inf) cells are never entered and diagonals never cut corners."""
    if not isinstance(costmap, CostMap):
        costmap = CostMap(np.asarray(costmap, dtype=np.float64))
    if world:
        cells = []
        for name, (x, y) in (("start", start), ("goal", goal)):
            r, c = costmap.world_to_cell(x, y)
            if not (0 <= r < costmap.shape[0] and 0 <= c < costmap.shape[1]):
                raise ValueError(f"{name} ({x}, {y}) m is off the cost map {costmap.source}")
            cells.append((int(r), int(c)))
        start, goal = cells
    start = (int(start[0]), int(start[1]))
    goal = (int(goal[0]), int(goal[1]))
    return least_cost_path_on_costs(costmap.cost, start, goal, connectivity)


def path_length(path: np.ndarray, resolution: float = 1.0) -> float:
    """Length of a cell path in metres (steps of 1 or sqrt(2) cells)."""
    path = np.asarray(path)
    if len(path) < 2:
        return 0.0
    steps = np.diff(path.astype(np.float64), axis=0)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum() * resolution)


def costmap_path_cost(costmap: CostMap | np.ndarray, path: np.ndarray) -> float:
    """Sum of the costs of the cells on ``path`` (start and goal included)."""
    cost = costmap.cost if isinstance(costmap, CostMap) else np.asarray(costmap, dtype=np.float64)
    return path_cost(cost, np.asarray(path))
