"""Test helpers that live in the package (as imitation does): dense references, random problems."""

from deep_irl.testing.dense import DenseMDP, dense_grid, dense_soft_vi, dense_tabular, dense_visitation
from deep_irl.testing.problems import lattice_mdp, random_grid, random_lattice

__all__ = [
    "DenseMDP",
    "dense_grid",
    "dense_soft_vi",
    "dense_tabular",
    "dense_visitation",
    "lattice_mdp",
    "random_grid",
    "random_lattice",
]
