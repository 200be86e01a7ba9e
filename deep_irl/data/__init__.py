"""Demonstration datasets (one versioned .npz format), the benchmark worlds that generate them, and
:class:`Problem`: a dataset split as planner tensors (what training and evaluation consume)."""

from deep_irl.data.dataset import (
    FORMAT_VERSION,
    DatasetError,
    GridDataset,
    LatticeDataset,
    atomic_savez,
    load_dataset,
    split_indices,
)
from deep_irl.data.lattice_paths import LatticePathDataset
from deep_irl.data.problem import Batch, Problem

__all__ = [
    "Batch",
    "Problem",
    "FORMAT_VERSION",
    "DatasetError",
    "GridDataset",
    "LatticeDataset",
    "LatticePathDataset",
    "atomic_savez",
    "load_dataset",
    "split_indices",
]
