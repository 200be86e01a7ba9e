"""Start mass as sparse entries: weight w enters map b at flat state s at step t.

A demonstration of L states planned with horizon T starts at step T - L, so it sees exactly its
own horizon; a dense (B, *state) start distribution is all at step 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from deep_irl.planning.bellman import MDPLike


@dataclass
class Starts:
    """Start mass as sparse entries: ``weight`` enters map ``batch`` at flat ``state``, step ``time``."""

    batch: torch.Tensor
    state: torch.Tensor
    weight: torch.Tensor
    time: torch.Tensor

    @classmethod
    def from_dense(cls, start: torch.Tensor) -> Starts:
        """All mass of a dense (B, *state) start distribution enters at step 0."""
        flat = start.flatten(1)  # (B, S), also for B = 0 (reshape(0, -1) is ambiguous)
        b, s = flat.nonzero(as_tuple=True)
        return cls(b, s, flat[b, s], torch.zeros_like(b))

    def to_dense(self, mdp: MDPLike, dtype: torch.dtype, time: int | None = None) -> torch.Tensor:
        """The mass entering at step ``time`` (all steps when None) as (B, *state)."""
        out = torch.zeros(mdp.batch_size, mdp.n_states, dtype=dtype, device=mdp.device)
        keep = slice(None) if time is None else self.time == time
        out.index_put_((self.batch[keep], self.state[keep]), self.weight[keep].to(dtype), accumulate=True)
        return out.view(mdp.batch_size, *mdp.state_shape)

    def check(self, mdp: MDPLike, horizon: int | None) -> None:
        """Clear errors for start mass off the map, on impassable states, negative or non-finite."""
        if self.batch.numel() == 0:
            return
        if bool((self.weight < 0).any()) or not bool(torch.isfinite(self.weight).all()):
            raise ValueError("start distribution must be finite and non-negative")
        if int(self.batch.min()) < 0 or int(self.batch.max()) >= mdp.batch_size:
            raise ValueError(f"start mass names a map outside 0..{mdp.batch_size - 1}")
        if int(self.state.min()) < 0 or int(self.state.max()) >= mdp.n_states:
            raise ValueError(f"start mass names a state outside 0..{mdp.n_states - 1}")
        ok = mdp.state_mask.reshape(mdp.batch_size, -1)[self.batch, self.state] | (self.weight == 0)
        if not bool(ok.all()):
            i = int((~ok).nonzero()[0])
            raise ValueError(
                f"start mass on map {int(self.batch[i])} lies on impassable state "
                f"{int(self.state[i])}; starts must be passable cells"
            )
        if horizon is None:
            if bool((self.time != 0).any()):
                raise ValueError("discounted planning takes start mass at step 0 only")
        elif int(self.time.min()) < 0 or int(self.time.max()) >= horizon:
            raise ValueError(f"start step outside 0..{horizon - 1} for horizon {horizon}")


def as_starts(start: torch.Tensor | Starts, mdp: MDPLike) -> Starts:
    """Accept a dense (B, *state) start distribution or :class:`Starts`."""
    if isinstance(start, Starts):
        return start
    start = torch.as_tensor(start, device=mdp.device)
    if start.shape == mdp.state_shape and mdp.batch_size == 1:
        start = start.unsqueeze(0)
    if start.shape != (mdp.batch_size, *mdp.state_shape):
        raise ValueError(
            f"start must be (B, *state) = {(mdp.batch_size, *mdp.state_shape)}, got {tuple(start.shape)}"
        )
    return Starts.from_dense(start)


def select_starts(starts: Starts, index: torch.Tensor, n_maps: int) -> Starts:
    """The start entries on maps ``index`` (of ``n_maps``), re-numbered 0..len(index)-1."""
    remap = torch.full((n_maps,), -1, dtype=torch.long, device=starts.batch.device)
    remap[index] = torch.arange(index.numel(), device=starts.batch.device)
    keep = remap[starts.batch] >= 0
    return Starts(remap[starts.batch[keep]], starts.state[keep], starts.weight[keep], starts.time[keep])


@dataclass
class Probes:
    """Points whose V_t a finite-horizon backward pass records as it goes: map ``batch``, flat
    ``state``, step ``time`` (0..T). A plan that keeps only some of its slices (a memory budget)
    still answers them exactly, without recomputing anything."""

    batch: torch.Tensor
    state: torch.Tensor
    time: torch.Tensor

    def __post_init__(self) -> None:
        order = torch.argsort(self.time, stable=True)
        times = self.time[order]
        self._order = order
        uniq, counts = torch.unique_consecutive(times, return_counts=True)
        ends = torch.cumsum(counts, 0).tolist()
        starts = [0, *ends[:-1]] if ends else []
        self._groups = {int(t): order[a:b] for t, a, b in zip(uniq.tolist(), starts, ends, strict=True)}

    def __len__(self) -> int:
        return int(self.time.numel())

    def at(self, t: int) -> torch.Tensor | None:
        """Indices of the probes at step ``t`` (None when there are none)."""
        return self._groups.get(int(t))

    def select(self, index: torch.Tensor, n_maps: int) -> tuple[Probes, torch.Tensor]:
        """The probes on maps ``index`` (of ``n_maps``), re-numbered 0..len(index)-1, and their
        positions in this set."""
        remap = torch.full((n_maps,), -1, dtype=torch.long, device=self.batch.device)
        remap[index] = torch.arange(index.numel(), device=self.batch.device)
        keep = (remap[self.batch] >= 0).nonzero().squeeze(1)
        return Probes(remap[self.batch[keep]], self.state[keep], self.time[keep]), keep
