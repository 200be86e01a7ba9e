"""Reward networks: features (B, C, *cells) -> rewards (B, *cells) (or (B, A, *cells)).

``*cells`` is (H, W) for grid maps and (S,) for lattice node features, so one network class
serves both where it makes sense (``linear`` and ``cell_mlp`` act on each cell alone; ``conv``
needs a grid). Feature normalisation lives in buffers (saved with the weights and baked into the
ONNX export), fitted on the training maps' passable cells.

The contract follows imitation's ``RewardNet``: a differentiable :meth:`forward` and a numpy
:meth:`predict` that runs in eval mode without gradients.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

OUTPUTS = ("free", "negative")


class RewardNet(nn.Module):
    """Base class: normalisation buffers, output head, numpy ``predict``.

    Args:
        in_channels: C, the number of feature channels.
        n_outputs: 1 for a state reward (the output is squeezed to (B, *cells)), A for a
            state-action reward (B, A, *cells).
        output: ``"free"`` (any sign) or ``"negative"`` (reward = -softplus(.): a positive cost,
            what shortest-path planners and cost maps expect).
    """

    spatial: bool = False  # True when the network mixes neighbouring cells (needs a grid)

    def __init__(self, in_channels: int, n_outputs: int = 1, output: str = "free") -> None:
        super().__init__()
        if output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {output!r}")
        self.in_channels = int(in_channels)
        self.n_outputs = int(n_outputs)
        self.output = output
        self.register_buffer("feature_mean", torch.zeros(in_channels))
        self.register_buffer("feature_std", torch.ones(in_channels))

    # ------------------------------------------------------------------ normalisation
    @torch.no_grad()
    def fit_normalization(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Set mean/std per channel from features (B, C, *cells) over the cells in ``mask``."""
        x = features.movedim(1, -1).reshape(-1, features.shape[1]).double()
        if mask is not None:
            x = x[mask.reshape(-1)]
        mean = x.mean(0)
        std = x.std(0, unbiased=False)
        std = torch.where(std > 1e-6, std, torch.ones_like(std))  # constant channels stay as they are
        self.feature_mean.copy_(mean.to(self.feature_mean.dtype))
        self.feature_std.copy_(std.to(self.feature_std.dtype))

    def normalize(self, features: torch.Tensor) -> torch.Tensor:
        shape = (1, -1) + (1,) * (features.ndim - 2)
        return (features - self.feature_mean.view(shape)) / self.feature_std.view(shape)

    # ------------------------------------------------------------------ forward
    def body(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised features (B, C, *cells) -> raw outputs (B, n_outputs, *cells)."""
        raise NotImplementedError  # abstract: each network defines its body

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if features.ndim < 3 or features.shape[1] != self.in_channels:
            raise ValueError(
                f"{type(self).__name__}: expected features (B, {self.in_channels}, *cells), got {tuple(features.shape)}"
            )
        out = self.body(self.normalize(features))
        if self.output == "negative":
            out = -F.softplus(out)
        return out.squeeze(1) if self.n_outputs == 1 else out

    @torch.no_grad()
    def predict(self, features: np.ndarray) -> np.ndarray:
        """Rewards for numpy features (B, C, *cells), in eval mode, without gradients.

        Raises ValueError on NaN/inf output for finite features (broken weights)."""
        was_training = self.training
        self.eval()
        try:
            x = torch.as_tensor(
                np.asarray(features), dtype=self.feature_mean.dtype, device=self.feature_mean.device
            )
            out = self(x).cpu().numpy()
        finally:
            self.train(was_training)
        if not np.all(np.isfinite(out)) and bool(torch.isfinite(x).all()):
            raise ValueError(
                f"{type(self).__name__}.predict: {int((~np.isfinite(out)).sum())} NaN/inf rewards for finite "
                "features: the weights are broken (a diverged run?); load a finite checkpoint"
            )
        return out


def _cellwise(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """Apply a Linear layer to the channel dimension of (B, C, *cells)."""
    return layer(x.movedim(1, -1)).movedim(-1, 1)


class LinearReward(RewardNet):
    """r = w . phi(s) + b (Ziebart et al. 2008)."""

    def __init__(self, in_channels: int, n_outputs: int = 1, output: str = "free") -> None:
        super().__init__(in_channels, n_outputs, output)
        self.linear = nn.Linear(in_channels, n_outputs)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def body(self, x: torch.Tensor) -> torch.Tensor:
        return _cellwise(self.linear, x)

    @property
    def weight(self) -> torch.Tensor:
        """(n_outputs, C) weights on *normalised* features."""
        return self.linear.weight


class CellMLP(RewardNet):
    """A per-cell MLP: the "fully convolutional network of width one" of Wulfmeier et al. 2015
    (1 x 1 convolutions), which works on grids and on lattice nodes alike."""

    def __init__(
        self, in_channels: int, hidden: int = 32, depth: int = 2, n_outputs: int = 1, output: str = "free"
    ) -> None:
        super().__init__(in_channels, n_outputs, output)
        layers: list[nn.Module] = []
        width = in_channels
        for _ in range(depth):
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        self.hidden = nn.Sequential(*layers)
        self.head = nn.Linear(width, n_outputs)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def body(self, x: torch.Tensor) -> torch.Tensor:
        h = self.hidden(x.movedim(1, -1))
        return self.head(h).movedim(-1, 1)


class ConvReward(RewardNet):
    """A fully convolutional network with spatial context: 3 x 3 (optionally dilated) layers,
    then 1 x 1 layers. Grids only. Borders are padded by replication, so edge cells see
    plausible context and every map size works.

    Args:
        hidden: channels of every layer.
        dilations: one 3 x 3 layer per entry, with that dilation (receptive field
            1 + 2 * sum(dilations) cells a side, counted on the layers' input).
        head_depth: 1 x 1 layers (ReLU) after the context layers, before the output.
        pointwise: 1 x 1 layers (ReLU, ``hidden`` channels) applied to each cell alone before the
            context layers: a per-cell MLP, as :class:`CellMLP`'s hidden layers. The context layers
            then mix the neighbours' embeddings, and the skip past them carries the cell's
            embedding instead of its raw features, so the network holds a per-cell MLP of
            ``pointwise + head_depth`` layers (with 2 + 1: CellMLP's function and one more layer)
            and context comes on top. 0 (the default): the context layers read the raw features. Use it when the features already describe a cell's neighbourhood
            (BinaryWorld: docs/results.md, "conv on BinaryWorld").
        context_dropout: probability of dropping each context channel (whole channels of a map,
            ``nn.Dropout2d``) in training, so the head cannot lean on a few context channels and
            keeps the cell's own (skip) features useful; off in eval mode. 0 (the default): none.
    """

    spatial = True

    def __init__(
        self,
        in_channels: int,
        hidden: int = 32,
        dilations: tuple[int, ...] = (1, 2),
        head_depth: int = 1,
        n_outputs: int = 1,
        output: str = "free",
        pointwise: int = 0,
        context_dropout: float = 0.0,
    ) -> None:
        super().__init__(in_channels, n_outputs, output)
        if pointwise < 0:
            raise ValueError(f"pointwise must be >= 0, got {pointwise}")
        if not 0.0 <= context_dropout < 1.0:
            raise ValueError(f"context_dropout must be in [0, 1), got {context_dropout}")
        self.dilations = tuple(int(d) for d in dilations)
        self.pointwise = int(pointwise)
        self.context_dropout = float(context_dropout)
        cell: list[nn.Module] = []
        width = in_channels
        for _ in range(self.pointwise):
            cell += [nn.Conv2d(width, hidden, 1), nn.ReLU()]
            width = hidden
        self.cell = nn.Sequential(*cell)
        skip = width  # the channels that skip past the context layers
        self.context = nn.ModuleList()
        for d in self.dilations:
            self.context.append(nn.Conv2d(width, hidden, 3, padding=0, dilation=d))
            width = hidden
        self.drop = nn.Dropout2d(self.context_dropout) if self.context_dropout > 0 else nn.Identity()
        # The cell's features (raw, or its pointwise embedding) skip past the context layers, so a
        # cell's own features stay easy to use.
        mix: list[nn.Module] = []
        for i in range(head_depth):
            mix += [nn.Conv2d(hidden + skip if i == 0 else hidden, hidden, 1), nn.ReLU()]
        self.mix = nn.Sequential(*mix)
        self.head = nn.Conv2d(hidden, n_outputs, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def body(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4:
            raise ValueError(f"ConvReward needs grid features (B, C, H, W), got {tuple(x.shape)}")
        e = self.cell(x)
        h = e
        for conv, d in zip(self.context, self.dilations, strict=True):
            h = F.relu(conv(F.pad(h, (d, d, d, d), mode="replicate")))
        return self.head(self.mix(torch.cat([self.drop(h), e], 1)))


MODELS = {"linear": LinearReward, "cell_mlp": CellMLP, "conv": ConvReward}
