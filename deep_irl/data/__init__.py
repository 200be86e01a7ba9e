"""Demonstration datasets (one versioned .npz format, three kinds behind one interface), the
benchmark worlds that generate them, the dataset rules a run applies, and :class:`Problem`: a
dataset split as planner tensors (what training and evaluation consume)."""

from deep_irl.data.archive import FORMAT_VERSION, DatasetError
from deep_irl.data.base import (
    Dataset,
    PlannerInputs,
    atomic_savez,
    load_dataset,
    split_indices,
)
from deep_irl.data.grid import GridDataset
from deep_irl.data.pose_lattice import PoseLatticeDataset
from deep_irl.data.problem import Batch, Problem
from deep_irl.data.ttc_lattice import TTCLatticeDataset

__all__ = [
    "Batch",
    "Dataset",
    "DatasetError",
    "FORMAT_VERSION",
    "GridDataset",
    "PlannerInputs",
    "PoseLatticeDataset",
    "Problem",
    "TTCLatticeDataset",
    "atomic_savez",
    "load_dataset",
    "split_indices",
]
