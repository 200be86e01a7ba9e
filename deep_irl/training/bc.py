"""Behaviour cloning on the lattice: a small classifier over the 5 meta-actions (a baseline to IRL).

Why: the question the driving benchmark asks is whether a *reward* (planned with) carries over to
traffic it never saw better than a policy that maps the same features straight to actions. So the
classifier sees exactly what the reward sees, the node features of the lattice, and nothing else:
for each action a it scores [f(root), f(next_state[root, a]), onehot(a)] with one MLP, and the
actions the root does not allow get -inf. Trained by cross-entropy on the expert's decisions.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from deep_irl.data import TTCLatticeDataset


class ActionClassifier(nn.Module):
    """Score each meta-action from the root's and its successor's node features.

    Args:
        n_features: F, node features per node.
        n_actions: A.
        hidden: width of the MLP's hidden layers (two of them).
    """

    def __init__(self, n_features: int, n_actions: int = 5, hidden: int = 32) -> None:
        super().__init__()
        self.n_features, self.n_actions = n_features, n_actions
        self.net = nn.Sequential(
            nn.Linear(2 * n_features + n_actions, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, x: torch.Tensor, available: torch.Tensor) -> torch.Tensor:
        """Logits (N, A) from inputs (N, A, 2F + A) and an availability mask (N, A)."""
        logits = self.net(x).squeeze(-1)
        return logits.masked_fill(~available, float("-inf"))


def classifier_inputs(
    features: np.ndarray, next_state: np.ndarray, available: np.ndarray, roots: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(inputs (N, A, 2F + A) float32, root availability (N, A) bool) for lattices stacked as
    features (N, S, F), next_state (N, S, A), available (N, S, A) and their roots (N,)."""
    n = np.arange(len(roots))
    A = next_state.shape[-1]
    root_f = features[n, roots]  # (N, F)
    succ = next_state[n, roots]  # (N, A)
    succ_f = features[n[:, None], succ]  # (N, A, F)
    onehot = np.broadcast_to(np.eye(A, dtype=np.float32), (len(roots), A, A))
    x = np.concatenate([np.broadcast_to(root_f[:, None], succ_f.shape), succ_f, onehot], axis=-1)
    return x.astype(np.float32), available[n, roots].astype(bool)


def dataset_inputs(ds: TTCLatticeDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inputs, availability, expert actions) of every decision of a lattice dataset."""
    if ds.actions is None:
        raise ValueError(
            f"{ds.source}: behaviour cloning needs the decisions' actions (TTCLatticeDataset.actions)"
        )
    m = np.asarray(ds.traj_map, dtype=np.int64)
    roots = np.array([int(t[0]) for t in ds.trajectories], dtype=np.int64)
    y = np.array([int(a[0]) for a in ds.actions], dtype=np.int64)
    x, av = classifier_inputs(ds.node_features[m], ds.next_state[m], ds.available[m], roots)
    return x, av, y


def train_classifier(
    ds: TTCLatticeDataset,
    seed: int = 0,
    steps: int = 400,
    lr: float = 3e-3,
    hidden: int = 32,
    batch: int = 256,
) -> ActionClassifier:
    """Fit an :class:`ActionClassifier` to the dataset's decisions (Adam, cross-entropy)."""
    x, av, y = dataset_inputs(ds)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = ActionClassifier(ds.node_features.shape[-1], ds.next_state.shape[-1], hidden)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    xt, avt, yt = torch.from_numpy(x), torch.from_numpy(av), torch.from_numpy(y)
    for _ in range(steps):
        idx = torch.from_numpy(rng.integers(0, len(y), size=min(batch, len(y))))
        loss = nn.functional.cross_entropy(model(xt[idx], avt[idx]), yt[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    return model


@torch.no_grad()
def predict_actions(model: ActionClassifier, x: np.ndarray, available: np.ndarray) -> np.ndarray:
    """The most likely available action of each decision (N,)."""
    return model(torch.from_numpy(x), torch.from_numpy(available)).argmax(-1).numpy()
