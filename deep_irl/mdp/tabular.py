"""Lattices (finite MDPs) as transition operators: a sparse next-state table, batched.

``next_state[b, s, a, k]`` is the k-th possible successor of taking action a in state s of
lattice b, reached with probability ``prob[b, s, a, k]``. Deterministic lattices have K = 1 and
no ``prob``. :meth:`expect` is a gather and :meth:`push` its adjoint, a scatter_add; no S x S
matrix is built.

Terminal states collect their state reward on arrival and nothing after. Unavailable actions
cannot be chosen; every non-terminal state needs at least one available action.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch


class TabularMDP:
    """A batch of B lattices with S states and A actions each.

    Args:
        next_state: long (S, A) or (B, S, A) for deterministic lattices; with ``prob``,
            (S, A, K) or (B, S, A, K).
        prob: float, same shape as ``next_state`` (stochastic lattices); sums to 1 over K.
        available: bool (S, A) or (B, S, A); default all True.
        terminal: bool (S,) or (B, S); default none.
        batch_size: repeat an unbatched lattice B times.

    Internally tables are stored action-major, (B, A, S, K), to match the planner's (B, A, S)
    Q-value layout.
    """

    def __init__(
        self,
        next_state: torch.Tensor,
        prob: torch.Tensor | None = None,
        available: torch.Tensor | None = None,
        terminal: torch.Tensor | None = None,
        batch_size: int | None = None,
    ) -> None:
        next_state = torch.as_tensor(next_state)
        if next_state.dtype not in (torch.int64, torch.int32, torch.int16, torch.uint8):
            raise TypeError(f"TabularMDP: next_state must be an integer tensor, got {next_state.dtype}")
        next_state = next_state.long()
        if prob is None:
            if next_state.ndim not in (2, 3):
                raise ValueError(
                    "TabularMDP: deterministic next_state must be (S, A) or (B, S, A), got "
                    f"shape {tuple(next_state.shape)}"
                )
            batched = next_state.ndim == 3
            next_state = next_state.unsqueeze(-1)
            prob_t = None
        else:
            prob_t = torch.as_tensor(prob, device=next_state.device)
            if not prob_t.is_floating_point():
                raise TypeError(f"TabularMDP: prob must be floating point, got {prob_t.dtype}")
            if prob_t.shape != next_state.shape or next_state.ndim not in (3, 4):
                raise ValueError(
                    "TabularMDP: with prob, next_state and prob must both be (S, A, K) or "
                    f"(B, S, A, K); got {tuple(next_state.shape)} and {tuple(prob_t.shape)}"
                )
            batched = next_state.ndim == 4
        if not batched:
            next_state = next_state.unsqueeze(0)
            prob_t = None if prob_t is None else prob_t.unsqueeze(0)
        B, S, A, K = next_state.shape
        if batch_size is not None:
            if B != 1 and B != batch_size:
                raise ValueError(f"TabularMDP: batch_size={batch_size} but next_state has B={B}")
            next_state = next_state.expand(batch_size, S, A, K)
            prob_t = None if prob_t is None else prob_t.expand(batch_size, S, A, K)
            B = batch_size
        dev = next_state.device
        avail = _batched_bool(available, (B, S, A), "available", dev, default=True)
        term = _batched_bool(terminal, (B, S), "terminal", dev, default=False)
        live = avail & ~term.unsqueeze(-1)
        bad = live.unsqueeze(-1) & ((next_state < 0) | (next_state >= S))
        if bool(bad.any()):
            b, s, a, _ = (int(i) for i in bad.nonzero()[0])
            raise ValueError(
                f"TabularMDP: next_state[{b}, {s}, {a}] = {next_state[b, s, a].tolist()} is outside "
                f"0..{S - 1}"
            )
        if prob_t is not None:
            if bool((prob_t < 0).any()) or not bool(torch.isfinite(prob_t).all()):
                raise ValueError("TabularMDP: prob must be finite and non-negative")
            err = (prob_t.sum(-1) - 1.0).abs().masked_fill(~live, 0.0)
            if bool((err > 1e-6).any()):
                b, s, a = (int(i) for i in (err > 1e-6).nonzero()[0])
                raise ValueError(
                    f"TabularMDP: prob[{b}, {s}, {a}] sums to {float(prob_t[b, s, a].sum()):.6g}, not 1"
                )
        stuck = ~term & ~avail.any(-1)
        if bool(stuck.any()):
            b, s = (int(i) for i in stuck.nonzero()[0])
            raise ValueError(
                f"TabularMDP: state {s} of lattice {b} is not terminal but has no available action; "
                "mark it terminal or make an action available"
            )
        # Unavailable / terminal rows may hold anything: point them at state 0 with weight 0.
        self._next = next_state.clamp(0, S - 1).masked_fill(~live.unsqueeze(-1), 0)
        self._next = self._next.permute(0, 2, 1, 3).contiguous()  # (B, A, S, K)
        self._prob = None if prob_t is None else prob_t.permute(0, 2, 1, 3).contiguous()
        # Deterministic tables: each (map, action, state)'s successor as an int32 index into the
        # flattened (B * S) values, for index_select (half the index traffic of gather's int64).
        self._flat_next = None
        if prob_t is None and B * S < 2**31:
            offset = (torch.arange(B, device=dev) * S).view(B, 1, 1, 1)
            self._flat_next = (self._next + offset).view(-1).to(torch.int32)
        self.available = avail.permute(0, 2, 1).contiguous()  # (B, A, S)
        self.terminal = term
        self.state_mask = torch.ones(B, S, dtype=torch.bool, device=dev)
        self.n_available = self.available.sum(1)
        first = (torch.arange(A, device=dev) == 0).view(1, -1, 1)
        self.choice_mask = (self.available & ~term.unsqueeze(1)) | (term.unsqueeze(1) & first)

    # ------------------------------------------------------------------ shape and device
    @property
    def batch_size(self) -> int:
        return self._next.shape[0]

    @property
    def n_actions(self) -> int:
        return self._next.shape[1]

    @property
    def n_states(self) -> int:
        return self._next.shape[2]

    @property
    def state_shape(self) -> tuple[int, ...]:
        return (self.n_states,)

    @property
    def device(self) -> torch.device:
        return self._next.device

    @property
    def deterministic(self) -> bool:
        return self._prob is None

    @property
    def next_state(self) -> torch.Tensor:
        """long (B, S, A, K), the user's layout (rows of unavailable actions point at 0)."""
        return self._next.permute(0, 2, 1, 3)

    @property
    def prob(self) -> torch.Tensor:
        """float (B, S, A, K): ones for deterministic lattices."""
        if self._prob is None:
            return torch.ones(self._next.shape, device=self.device).permute(0, 2, 1, 3)
        return self._prob.permute(0, 2, 1, 3)

    def to(self, device: torch.device | str) -> TabularMDP:
        """A copy of this MDP on ``device``."""
        return self.select(torch.arange(self.batch_size), device=device)

    def select(
        self, index: Sequence[int] | torch.Tensor, device: torch.device | str | None = None
    ) -> TabularMDP:
        """The sub-batch ``index`` (optionally moved to ``device``)."""
        index = torch.as_tensor(index, device=self.device, dtype=torch.long)
        dev = self.device if device is None else device
        prob = None if self._prob is None else self.prob[index].to(dev)
        nxt = self.next_state[index].to(dev)
        return TabularMDP(
            nxt if prob is not None else nxt.squeeze(-1),
            prob,
            self.available.permute(0, 2, 1)[index].to(dev),
            self.terminal[index].to(dev),
        )

    # ------------------------------------------------------------------ operators
    def expect(self, values: torch.Tensor) -> torch.Tensor:
        """E[V(s') | s, a] as (B, A, S) for values (B, S); 0 where a is unavailable."""
        B, A, S, K = self._next.shape
        g = values.gather(1, self._next.view(B, -1)).view(B, A, S, K)
        if self._prob is not None:
            g = (g * self._prob.to(values.dtype)).sum(-1)
        else:
            g = g.squeeze(-1)
        return g * self.available.to(values.dtype)

    def push(self, mass: torch.Tensor) -> torch.Tensor:
        """The adjoint of :meth:`expect`: mass (B, A, S) on (s, a) -> next-state mass (B, S)."""
        B, A, S, K = self._next.shape
        m = mass * self.available.to(mass.dtype)
        if self._prob is not None:
            m = m.unsqueeze(-1) * self._prob.to(mass.dtype)
        out = torch.zeros(B, S, dtype=mass.dtype, device=mass.device)
        return out.scatter_add(1, self._next.view(B, -1), m.reshape(B, -1))

    # ------------------------------------------------------------------ fused weighted operators
    # The same interface as StateLatticeMDP's (a table needs no padding: margin 0).
    margin = 0

    def pad_states(self, x: torch.Tensor, value: float = 0.0) -> torch.Tensor:
        """No padding for a table: ``x`` itself."""
        return x

    def expect_sum(
        self,
        values: torch.Tensor,
        weights: torch.Tensor,
        *,
        out: torch.Tensor | None = None,
        padded: bool = False,
    ) -> torch.Tensor:
        """sum_a weights(s, a) E[V(s') | s, a] as (B, S), for weights (B, A, S) (0 where unavailable)."""
        if self._prob is not None:
            return torch.sum(weights * self.expect(values), 1, out=out)
        # Deterministic: gather V(next), weight it in place, sum over actions (no availability
        # product: the weights are 0 where an action is unavailable, and V is finite).
        return torch.sum(self._successor_values(values).mul_(weights), 1, out=out)

    def push_weighted(
        self, mass: torch.Tensor, weights: torch.Tensor, *, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The adjoint of :meth:`expect_sum`: ``push(weights * mass[:, None])`` for a state mass (B, S)."""
        if self._prob is not None:
            res = self.push(weights * mass.unsqueeze(1))
            return res if out is None else out.copy_(res)
        B, A, S, _ = self._next.shape
        m = torch.mul(weights, mass.unsqueeze(1))  # 0 where unavailable (weights are)
        out = torch.zeros(B, S, dtype=m.dtype, device=m.device) if out is None else out.zero_()
        return out.scatter_add_(1, self._next.view(B, -1), m.view(B, -1))

    def accumulate_successor(
        self, acc: torch.Tensor, mass: torch.Tensor, values: torch.Tensor, *, padded: bool = False
    ) -> torch.Tensor:
        """In place: acc(s, a) += mass(s) * E[values(s') | s, a] (any value where a is
        unavailable: the caller weights acc by weights that are 0 there)."""
        return acc.add_(self._successor_values(values).mul_(mass.unsqueeze(1)))

    def scale_by_successor(
        self, weights: torch.Tensor, num: torch.Tensor, den: torch.Tensor, *, padded: bool = False
    ) -> torch.Tensor:
        """In place: weights(s, a) *= E[num(s') | s, a] * den(s) (deterministic tables: num(next);
        weights stay 0 where an action is unavailable)."""
        return weights.mul_(self._successor_values(num)).mul_(den.unsqueeze(1))

    def _successor_values(self, values: torch.Tensor) -> torch.Tensor:
        """E[V(s') | s, a] as a new (B, A, S) tensor, without the availability mask (the fused
        operators' weights carry it)."""
        if self._prob is not None:
            return self.expect(values)
        B, A, S, _ = self._next.shape
        if self._flat_next is not None and values.is_contiguous():
            return values.view(-1).index_select(0, self._flat_next).view(B, A, S)
        return values.gather(1, self._next.view(B, -1)).view(B, A, S)

    # ------------------------------------------------------------------ sparse access
    def successors_at(self, batch: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The possible next states of each action at (batch, state) and their probabilities.

        Returns ``(next, prob)``, both (K, A, J) with J the table's K. Unavailable actions have
        probability 0.
        """
        nxt = self._next[batch, :, state]  # (K, A, J)
        if self._prob is not None:
            prob = self._prob[batch, :, state]
        else:
            prob = torch.ones(nxt.shape, dtype=torch.float64, device=nxt.device)
        return nxt, prob * self.available[batch, :, state].unsqueeze(-1).to(prob.dtype)


def _batched_bool(
    x: torch.Tensor | None, shape: tuple[int, ...], name: str, device: torch.device, default: bool
) -> torch.Tensor:
    if x is None:
        return torch.full(shape, default, dtype=torch.bool, device=device)
    x = torch.as_tensor(x, device=device)
    if x.dtype != torch.bool:
        raise TypeError(f"TabularMDP: {name} must be a bool tensor, got {x.dtype}")
    if x.ndim == len(shape) - 1:
        x = x.unsqueeze(0)
    if x.shape[1:] != shape[1:] or x.shape[0] not in (1, shape[0]):
        raise ValueError(f"TabularMDP: {name} must have shape {shape[1:]} or {shape}, got {tuple(x.shape)}")
    return x.expand(shape).clone()
