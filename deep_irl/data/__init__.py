"""Demonstration datasets (one versioned .npz format) and the benchmark worlds that generate them."""

from deep_irl.data.dataset import (
    FORMAT_VERSION,
    DatasetError,
    GridDataset,
    LatticeDataset,
    atomic_savez,
    load_dataset,
    split_indices,
)

__all__ = [
    "FORMAT_VERSION",
    "DatasetError",
    "GridDataset",
    "LatticeDataset",
    "atomic_savez",
    "load_dataset",
    "split_indices",
]
