"""Reward networks over per-cell (or per-node) features, and how configs build them."""

from deep_irl.rewards.lattice import LatticeReward
from deep_irl.rewards.nets import MODELS, CellMLP, ConvReward, LinearReward, RewardNet

__all__ = ["MODELS", "CellMLP", "ConvReward", "LatticeReward", "LinearReward", "RewardNet"]
