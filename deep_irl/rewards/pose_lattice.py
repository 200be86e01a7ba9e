"""The state-action reward of a kinematic state lattice: a learned cell cost swept by each primitive
plus learned non-negative penalties on the primitive's own features.

    r((k, r, c), p) = - len(p) * mean_{(dr, dc) in swept(p)} cost(r + dr, c + dc) - w . phi(p)

``len(p)`` is the primitive's length in cells (metres / grid resolution), ``cost`` >= 0 comes from
any cell network (``linear``, ``cell_mlp``, ``conv``; built with ``output="negative"``, cost =
-output), ``phi(p)`` = (turn, reverse, |heading change| rad) (:data:`deep_irl.mdp.primitives.
FEATURE_NAMES`) and ``w = softplus(raw) >= 0``: a turn or a reversal can only cost extra. The
optional *stay* action costs the cell's own cost. The mean over swept cells is one
``conv2d`` of the cost map with one kernel per primitive (weight 1 / n at its n swept offsets).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from deep_irl.mdp.primitives import FEATURE_NAMES, PrimitiveSet
from deep_irl.rewards.nets import MODELS, RewardNet


class PoseLatticeReward(nn.Module):
    """Cell features (B, C, H, W) -> state-action rewards (B, A, K, H, W) on the pose lattice.

    Args:
        in_channels: C.
        primitives: the lattice's :class:`~deep_irl.mdp.primitives.PrimitiveSet`.
        cell: ``"linear"``, ``"cell_mlp"`` or ``"conv"``: the network of the cell cost.
        cell_kwargs: its arguments (``hidden``, ``depth``, ``dilations``, ...).
        stay: whether the MDP has the *stay* action (one more action, the last).
        init_weight: initial value of every primitive penalty w.
        penalty_gain: w = softplus(gain * raw): Adam moves every parameter by about the learning
            rate per step, so the few penalties (of order 1 to 10) get ``gain`` times the network's
            pace instead of needing thousands of steps.
    """

    def __init__(
        self,
        in_channels: int,
        primitives: PrimitiveSet,
        cell: str = "cell_mlp",
        cell_kwargs: dict | None = None,
        stay: bool = False,
        init_weight: float = 0.1,
        penalty_gain: float = 20.0,
    ) -> None:
        super().__init__()
        if cell not in MODELS:
            raise ValueError(f"cell must be one of {sorted(MODELS)}, got {cell!r}")
        kwargs = dict(cell_kwargs or {})
        kwargs.pop("output", None)
        self.cell: RewardNet = MODELS[cell](in_channels, output="negative", **kwargs)
        self.in_channels = int(in_channels)
        self.primitives = primitives
        self.stay = bool(stay)
        self.output = "state_action"
        P = len(primitives)
        m = primitives.margin
        kernel = torch.zeros(P, 1, 2 * m + 1, 2 * m + 1)
        for p, cells in enumerate(primitives.swept):
            for dr, dc in cells.tolist():
                kernel[p, 0, m + dr, m + dc] += 1.0 / len(cells)
        self.register_buffer("kernel", kernel, persistent=False)
        self.register_buffer(
            "length", torch.tensor(primitives.length_cells, dtype=torch.float32), persistent=False
        )
        self.register_buffer("phi", torch.tensor(primitives.features, dtype=torch.float32), persistent=False)
        table = primitives.table.reshape(-1).copy()
        table[table < 0] = P  # the zero row appended in forward
        self.register_buffer("table", torch.from_numpy(table), persistent=False)
        inv = math.log(math.expm1(init_weight)) if init_weight > 0 else -20.0
        self.penalty_gain = float(penalty_gain)
        self.raw_weight = nn.Parameter(torch.full((len(FEATURE_NAMES),), inv / self.penalty_gain))

    @property
    def feature_mean(self) -> torch.Tensor:
        return self.cell.feature_mean

    @property
    def feature_std(self) -> torch.Tensor:
        return self.cell.feature_std

    @property
    def weights(self) -> torch.Tensor:
        """The primitive penalties w >= 0, in the order of ``FEATURE_NAMES``."""
        return F.softplus(self.penalty_gain * self.raw_weight)

    def weight_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(FEATURE_NAMES, self.weights.detach().cpu(), strict=True)}

    @torch.no_grad()
    def fit_normalization(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Normalise the cell network's features over the cells of ``mask`` ((B, H, W) or a
        (B, K, H, W) pose mask: a cell counts when any heading there is a state)."""
        if mask is not None and mask.ndim == features.ndim:
            mask = mask.any(1)
        self.cell.fit_normalization(features, mask)

    def cell_cost(self, features: torch.Tensor) -> torch.Tensor:
        """The learned cost per cell (B, H, W), >= 0."""
        return -self.cell(features)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if features.ndim != 4:
            raise ValueError(
                f"PoseLatticeReward needs grid features (B, C, H, W), got {tuple(features.shape)}"
            )
        cost = self.cell_cost(features)
        B, H, W = cost.shape
        m = self.kernel.shape[-1] // 2
        swept = F.conv2d(cost.unsqueeze(1), self.kernel.to(cost.dtype), padding=m)  # (B, P, H, W) mean cost
        penalty = self.phi.to(cost.dtype) @ self.weights.to(cost.dtype)  # (P,)
        r = -(self.length.to(cost.dtype).view(1, -1, 1, 1) * swept) - penalty.view(1, -1, 1, 1)
        r = torch.cat([r, r.new_zeros(B, 1, H, W)], 1)
        K, A = self.primitives.table.shape
        out = r[:, self.table].view(B, K, A, H, W).transpose(1, 2)
        if self.stay:
            out = torch.cat([out, (-cost).unsqueeze(1).unsqueeze(1).expand(B, 1, K, H, W)], 1)
        return out

    @torch.no_grad()
    def predict(self, features: np.ndarray) -> np.ndarray:
        was = self.training
        self.eval()
        try:
            x = torch.as_tensor(
                np.asarray(features), dtype=self.feature_mean.dtype, device=self.feature_mean.device
            )
            return self(x).cpu().numpy()
        finally:
            self.train(was)
