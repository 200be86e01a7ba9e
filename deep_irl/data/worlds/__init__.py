"""Benchmark worlds that generate :class:`~deep_irl.data.GridDataset` files (docs/worlds.md).

* :func:`make_objectworld` -- ObjectWorld (Levine et al. 2011): distances to coloured objects.
* :func:`make_binaryworld` -- BinaryWorld (Wulfmeier et al. 2015): counts of blue neighbours.
* :func:`make_navigation` -- procedural outdoor maps with a hidden traversal cost and least-cost
  expert paths to a goal.
* :func:`make_car_lattice` -- the same terrain driven by a car on a (x, y, heading) state lattice
  (a :class:`~deep_irl.data.pose_lattice.PoseLatticeDataset`).

Each module also exposes the pure feature and reward functions, so hand-built maps can be checked.
"""

from deep_irl.data.worlds.binaryworld import (
    binaryworld_feature_names,
    binaryworld_features,
    binaryworld_reward,
    make_binaryworld,
)
from deep_irl.data.worlds.car import CarPenalties, car_primitives, make_car_lattice
from deep_irl.data.worlds.navigation import (
    NavigationCost,
    generate_terrain,
    make_navigation,
    navigation_cost,
    navigation_features,
    navigation_reward,
)
from deep_irl.data.worlds.objectworld import (
    make_objectworld,
    objectworld_feature_names,
    objectworld_features,
    objectworld_reward,
)

__all__ = [
    "CarPenalties",
    "car_primitives",
    "make_car_lattice",
    "NavigationCost",
    "binaryworld_feature_names",
    "binaryworld_features",
    "binaryworld_reward",
    "generate_terrain",
    "make_binaryworld",
    "make_navigation",
    "make_objectworld",
    "navigation_cost",
    "navigation_features",
    "navigation_reward",
    "objectworld_feature_names",
    "objectworld_features",
    "objectworld_reward",
]
