"""Reward networks over per-cell (or per-node) features, and how configs build them."""

from deep_irl.rewards.nets import MODELS, CellMLP, ConvReward, LinearReward, RewardNet
from deep_irl.rewards.pose_lattice import PoseLatticeReward

#: the name checkpoints trained before the pose-lattice rename record as their ``_target_``
LatticeReward = PoseLatticeReward

__all__ = ["MODELS", "CellMLP", "ConvReward", "PoseLatticeReward", "LinearReward", "RewardNet"]
