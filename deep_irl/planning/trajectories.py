"""Demonstrations as padded tensors on a batch of MDPs, and the statistics MaxEnt IRL needs from them.

A demonstration is a sequence of L flat state indices on map ``batch`` (optionally with the action
taken at each state). With a finite horizon T a demonstration of L <= T states is planned as the
*last* L steps (it starts at step T - L), so every demonstration sees its own horizon. Weights
average demonstrations per map by default, so each map's expert visitation sums to the mean
(discounted) demonstration length.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from deep_irl.planning.bellman import MDPLike
from deep_irl.planning.starts import Starts


@dataclass
class Trajectories:
    """N demonstrations: ``states`` (N, L) long flat indices padded with -1, ``lengths`` (N,),
    ``batch`` (N,) map index, optional ``actions`` (N, L) padded with -1 (action at each state; the
    last may be -1 when the final action was not recorded), optional ``horizons`` (N,): the steps
    each demonstration is planned over (>= its length; goal-directed demonstrations may get more
    room than they used)."""

    batch: torch.Tensor
    states: torch.Tensor
    lengths: torch.Tensor
    actions: torch.Tensor | None = None
    horizons: torch.Tensor | None = None  # planned steps per demonstration (default: its length)

    @classmethod
    def from_lists(
        cls,
        states: Sequence[Sequence[int]],
        batch: Sequence[int] | None = None,
        actions: Sequence[Sequence[int]] | None = None,
        device: torch.device | str | None = None,
    ) -> Trajectories:
        """Build from Python lists of flat state indices (and optionally actions)."""
        n = len(states)
        if n == 0:
            raise ValueError("Trajectories: no demonstrations given")
        L = max(len(s) for s in states)
        st = torch.full((n, L), -1, dtype=torch.long)
        for i, s in enumerate(states):
            if len(s) == 0:
                raise ValueError(f"Trajectories: demonstration {i} is empty")
            st[i, : len(s)] = torch.as_tensor(list(s), dtype=torch.long)
        lengths = torch.tensor([len(s) for s in states], dtype=torch.long)
        b = (
            torch.zeros(n, dtype=torch.long)
            if batch is None
            else torch.as_tensor(list(batch), dtype=torch.long)
        )
        act = None
        if actions is not None:
            act = torch.full((n, L), -1, dtype=torch.long)
            for i, a in enumerate(actions):
                if len(a) not in (len(states[i]), len(states[i]) - 1):
                    raise ValueError(
                        f"Trajectories: demonstration {i} has {len(states[i])} states but {len(a)} "
                        "actions (need one per state, or one fewer)"
                    )
                act[i, : len(a)] = torch.as_tensor(list(a), dtype=torch.long)
        out = cls(b, st, lengths, act)
        return out.to(device) if device is not None else out

    def to(self, device: torch.device | str) -> Trajectories:
        return Trajectories(
            self.batch.to(device),
            self.states.to(device),
            self.lengths.to(device),
            None if self.actions is None else self.actions.to(device),
            None if self.horizons is None else self.horizons.to(device),
        )

    @property
    def planned_steps(self) -> torch.Tensor:
        """Steps each demonstration is planned over: ``horizons`` or, by default, its length."""
        return self.lengths if self.horizons is None else self.horizons

    def __len__(self) -> int:
        return self.states.shape[0]

    @property
    def max_length(self) -> int:
        return int(self.lengths.max())

    def weights(self, n_maps: int, normalize: str = "map") -> torch.Tensor:
        """Per-demonstration weight: 1 / (demos on its map) (``"map"``), 1 / N (``"all"``) or 1."""
        ones = torch.ones(len(self), dtype=torch.float64, device=self.batch.device)
        if normalize == "map":
            count = torch.zeros(n_maps, dtype=torch.float64, device=self.batch.device).index_add(
                0, self.batch, ones
            )
            return ones / count[self.batch]
        if normalize == "all":
            return ones / len(self)
        if normalize == "none":
            return ones
        raise ValueError(f"normalize must be 'map', 'all' or 'none', got {normalize!r}")

    def check(self, mdp: MDPLike, horizon: int | None = None) -> None:
        """Raise a clear error for a demonstration off the MDP (the data layer checks moves)."""
        if len(self) and (int(self.batch.min()) < 0 or int(self.batch.max()) >= mdp.batch_size):
            raise ValueError(f"a demonstration names a map outside 0..{mdp.batch_size - 1}")
        steps = torch.arange(self.states.shape[1], device=self.states.device)
        inside = steps.unsqueeze(0) < self.lengths.unsqueeze(1)
        s = self.states
        if bool(((s < 0) | (s >= mdp.n_states))[inside].any()):
            i = int((((s < 0) | (s >= mdp.n_states)) & inside).any(1).nonzero()[0])
            raise ValueError(f"demonstration {i} holds a state outside 0..{mdp.n_states - 1}")
        ok = mdp.state_mask.reshape(mdp.batch_size, -1)[self.batch.unsqueeze(1), s.clamp(min=0)]
        if bool((~ok & inside).any()):
            i, k = (int(v) for v in (~ok & inside).nonzero()[0])
            raise ValueError(f"demonstration {i} step {k} is on an impassable cell")
        if horizon is not None and int(self.planned_steps.max()) > horizon:
            raise ValueError(
                f"a demonstration is planned over {int(self.planned_steps.max())} steps, more than the horizon {horizon}"
            )
        if self.horizons is not None and bool((self.horizons < self.lengths).any()):
            raise ValueError("a demonstration's planned horizon is shorter than the demonstration")

    def start_times(self, horizon: int | None) -> torch.Tensor:
        """Step at which each demonstration enters the plan: T - (planned steps) (finite; T - L by
        default) or 0 (discounted)."""
        if horizon is None:
            return torch.zeros_like(self.lengths)
        return horizon - self.planned_steps

    def starts(self, mdp: MDPLike, horizon: int | None, normalize: str = "map") -> Starts:
        """The demonstrations' own start distribution, each entering at its own start step."""
        w = self.weights(mdp.batch_size, normalize)
        return Starts(self.batch, self.states[:, 0], w, self.start_times(horizon))

    def visitation(
        self,
        mdp: MDPLike,
        gamma: float = 1.0,
        normalize: str = "map",
        per_action: bool = False,
        dtype: torch.dtype = torch.float32,
    ) -> torch.Tensor:
        """Expert visitations (B, *state): weighted, gamma^k-discounted counts of visited states.

        With ``per_action``, state-action counts (B, A, *state) (needs ``actions``; steps
        without a recorded action are left out).
        """
        w = self.weights(mdp.batch_size, normalize)
        L = self.states.shape[1]
        k = torch.arange(L, device=self.states.device)
        inside = k.unsqueeze(0) < self.lengths.unsqueeze(1)
        disc = (gamma ** k.to(torch.float64)).unsqueeze(0) * w.unsqueeze(1)
        B, S = mdp.batch_size, mdp.n_states
        if not per_action:
            idx = (self.batch.unsqueeze(1) * S + self.states.clamp(min=0))[inside]
            out = torch.zeros(B * S, dtype=torch.float64, device=self.states.device)
            out.index_add_(0, idx, disc.expand_as(self.states.to(torch.float64))[inside])
            return out.view(B, *mdp.state_shape).to(dtype)
        if self.actions is None:
            raise ValueError("per-action expert visitation needs demonstrations with actions")
        has = inside & (self.actions >= 0)
        A = mdp.n_actions
        idx = ((self.batch.unsqueeze(1) * A + self.actions.clamp(min=0)) * S + self.states.clamp(min=0))[has]
        out = torch.zeros(B * A * S, dtype=torch.float64, device=self.states.device)
        out.index_add_(0, idx, disc.expand_as(self.states.to(torch.float64))[has])
        return out.view(B, A, *mdp.state_shape).to(dtype)
