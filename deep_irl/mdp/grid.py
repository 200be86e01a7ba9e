"""Grid maps as transition operators: a batch of (H, W) maps with stencil moves.

Semantics (docs/mdp.md states the same rules):

* Action 0 is *stay*; actions 1.. are the moves in :attr:`GridMDP.moves`.
* A move is **valid** in cell s when its target is on the map and passable; a diagonal move also
  needs both orthogonal neighbours passable (no corner cutting). *Stay* is valid in every
  passable cell. (The rule lives in :mod:`deep_irl.mdp.moves`.)
* ``invalid="mask"``: only valid actions are available (an invalid one has probability 0).
  ``invalid="stay"``: every action is available and an invalid one leaves the agent in place.
* ``slip``: with that probability the executed action is drawn uniformly from the actions
  available in the cell (the chosen one included), else the chosen action is executed.
* ``goals``: terminal cells. Their reward is collected on arrival and nothing happens after.
* Impassable cells are not states: they are never reached and carry no value or visitation.
  Maps of different sizes share a batch by padding with impassable cells.

Nothing here builds an S x S matrix: :meth:`expect` gathers values through shifted views and
:meth:`push` scatters mass back through the same shifts.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

from deep_irl.mdp.moves import MOVES_4, MOVES_8, batched_mask, moves_for, valid_moves

__all__ = ["MOVES_4", "MOVES_8", "GridMDP", "pad_maps"]

INVALID_MODES = ("mask", "stay")


class GridMDP:
    """A batch of grid maps with stay + 4 or 8 moves.

    Args:
        passable: bool (H, W) or (B, H, W); True where the agent may be.
        connectivity: 4 or 8.
        invalid: ``"mask"`` (invalid actions unavailable) or ``"stay"`` (they leave the agent
            in place, as in the classic ObjectWorld).
        slip: probability in [0, 1) that the executed action is drawn uniformly from the
            actions available in the cell.
        goals: optional bool, same shape as ``passable``: terminal cells.

    Attributes:
        moves: list of (dr, dc) per action; ``moves[0] == (0, 0)`` is *stay*. Rows grow downwards
            (dr = +1 is one row down), columns to the right.
        valid: bool (B, A, H, W), the move rule above.
        available: bool (B, A, H, W), the actions an agent may choose.
        terminal: bool (B, H, W) (all False without goals).
        state_mask: bool (B, H, W), the passable cells (the states).
    """

    def __init__(
        self,
        passable: torch.Tensor,
        connectivity: int = 8,
        invalid: str = "mask",
        slip: float = 0.0,
        goals: torch.Tensor | None = None,
    ) -> None:
        passable = batched_mask(passable, "GridMDP")
        if connectivity not in (4, 8):
            raise ValueError(f"GridMDP: connectivity must be 4 or 8, got {connectivity}")
        if invalid not in INVALID_MODES:
            raise ValueError(f"GridMDP: invalid must be one of {INVALID_MODES}, got {invalid!r}")
        slip = float(slip)
        if not 0.0 <= slip < 1.0:
            raise ValueError(f"GridMDP: slip must be in [0, 1), got {slip}")
        self.connectivity = connectivity
        self.invalid = invalid
        self.slip = slip
        self.moves: list[tuple[int, int]] = list(moves_for(connectivity))
        self.state_mask = passable
        if goals is None:
            terminal = torch.zeros_like(passable)
        else:
            goals = torch.as_tensor(goals, device=passable.device)
            if goals.dtype != torch.bool:
                raise TypeError(f"GridMDP: goals must be a bool tensor, got {goals.dtype}")
            if goals.ndim == 2:
                goals = goals.unsqueeze(0)
            if goals.shape != passable.shape:
                raise ValueError(
                    f"GridMDP: goals shape {tuple(goals.shape)} != passable shape {tuple(passable.shape)}"
                )
            if bool((goals & ~passable).any()):
                raise ValueError("GridMDP: a goal lies on an impassable cell; goals must be passable")
            terminal = goals
        self.terminal = terminal
        self.valid = valid_moves(passable, self.moves)
        if invalid == "mask":
            self.available = self.valid
        else:
            self.available = passable.unsqueeze(1).expand_as(self.valid).clone()
        self.n_available = self.available.sum(1)
        # Cells where nothing is chosen (impassable or terminal) get a dummy action 0 in the
        # planner, so that logsumexp never sees an all -inf row (which breaks autograd).
        live = (self.state_mask & ~self.terminal).unsqueeze(1)
        first = (torch.arange(len(self.moves), device=passable.device) == 0).view(1, -1, 1, 1)
        self.choice_mask = (self.available & live) | (~live & first)

    # ------------------------------------------------------------------ shape and device
    @property
    def batch_size(self) -> int:
        return self.state_mask.shape[0]

    @property
    def n_actions(self) -> int:
        return len(self.moves)

    @property
    def state_shape(self) -> tuple[int, ...]:
        return tuple(self.state_mask.shape[1:])

    @property
    def n_states(self) -> int:
        return self.state_mask.shape[1] * self.state_mask.shape[2]

    @property
    def device(self) -> torch.device:
        return self.state_mask.device

    @property
    def deterministic(self) -> bool:
        return self.slip == 0.0

    def to(self, device: torch.device | str) -> GridMDP:
        """A copy of this MDP on ``device``."""
        return GridMDP(
            self.state_mask.to(device),
            self.connectivity,
            self.invalid,
            self.slip,
            self.terminal.to(device) if bool(self.terminal.any()) else None,
        )

    def select(self, index: Sequence[int] | torch.Tensor) -> GridMDP:
        """The sub-batch of maps ``index``."""
        index = torch.as_tensor(index, device=self.device, dtype=torch.long)
        return GridMDP(
            self.state_mask[index], self.connectivity, self.invalid, self.slip, self.terminal[index]
        )

    # ------------------------------------------------------------------ operators
    def _shifted(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, H, W) -> (B, A, H, W) with out[:, a, r, c] = x[:, r + dr_a, c + dc_a] (0 off-map)."""
        H, W = self.state_shape
        xp = F.pad(x, (1, 1, 1, 1))
        return torch.stack([xp[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in self.moves], 1)

    def next_values(self, values: torch.Tensor) -> torch.Tensor:
        """(B, H, W) -> (B, A, H, W): the value of the cell each *executed* action leads to."""
        shifted = self._shifted(values)
        if self.invalid == "stay":
            return torch.where(self.valid, shifted, values.unsqueeze(1))
        return shifted.masked_fill(~self.valid, 0.0)

    def expect(self, values: torch.Tensor) -> torch.Tensor:
        """E[V(s') | s, a] as (B, A, H, W) for values (B, H, W); 0 where a is unavailable."""
        nxt = self.next_values(values)
        if self.slip > 0.0:
            avail = self.available.to(values.dtype)
            mean = (nxt * avail).sum(1, keepdim=True) / self.n_available.clamp(min=1).unsqueeze(1)
            nxt = (1.0 - self.slip) * nxt + self.slip * mean
        return nxt * self.available.to(values.dtype)

    def push(self, mass: torch.Tensor) -> torch.Tensor:
        """The adjoint of :meth:`expect`: mass (B, A, H, W) on (s, a) -> next-state mass (B, H, W)."""
        if self.slip > 0.0:
            avail = self.available.to(mass.dtype)
            total = mass.sum(1, keepdim=True) / self.n_available.clamp(min=1).unsqueeze(1)
            mass = (1.0 - self.slip) * mass + self.slip * avail * total
        H, W = self.state_shape
        valid = self.valid.to(mass.dtype)
        moved = mass * valid
        out = F.pad(torch.zeros_like(mass[:, 0]), (1, 1, 1, 1))
        for a, (dr, dc) in enumerate(self.moves):
            out[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] += moved[:, a]
        out = out[:, 1:-1, 1:-1]
        if self.invalid == "stay":
            out = out + (mass * (1.0 - valid)).sum(1)
        return out

    # ------------------------------------------------------------------ sparse access
    def flat_index(self, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
        """Flat state index r * W + c."""
        return rows * self.state_shape[1] + cols

    def successors_at(self, batch: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The possible next states of each action at (batch, flat state) and their probabilities.

        Returns ``(next, prob)``, both (K, A, J): J = 1 without slip, 1 + A with slip (the
        chosen action's target, then the target of each action slip may execute instead).
        Unavailable actions have probability 0.
        """
        H, W = self.state_shape
        r, c = state // W, state % W
        dr = torch.tensor([m[0] for m in self.moves], device=self.device)
        dc = torch.tensor([m[1] for m in self.moves], device=self.device)
        valid = self.valid[batch, :, r, c]  # (K, A)
        avail = self.available[batch, :, r, c].to(torch.float64)
        nr = (r.unsqueeze(1) + dr).clamp(0, H - 1)
        nc = (c.unsqueeze(1) + dc).clamp(0, W - 1)
        target = torch.where(valid, nr * W + nc, state.unsqueeze(1))  # (K, A); invalid -> stay put
        if self.slip == 0.0:
            return target.unsqueeze(-1), avail.unsqueeze(-1)
        K, A = target.shape
        n = avail.sum(1, keepdim=True).clamp(min=1)
        nxt = torch.cat([target.unsqueeze(-1), target.unsqueeze(1).expand(K, A, A)], -1)
        prob = torch.cat(
            [
                (1.0 - self.slip) * avail.unsqueeze(-1),
                self.slip * avail.unsqueeze(-1) * (avail / n).unsqueeze(1).expand(K, A, A),
            ],
            -1,
        )
        return nxt, prob


def pad_maps(maps: Sequence[torch.Tensor], value: float | bool = False) -> torch.Tensor:
    """Stack (H_i, W_i[, ...]) or (C, H_i, W_i) maps of different sizes into one padded batch.

    The last two dimensions are padded at the bottom/right with ``value`` (False for
    ``passable``: padding is impassable, so it changes nothing in the planner).
    """
    H = max(m.shape[-2] for m in maps)
    W = max(m.shape[-1] for m in maps)
    out = []
    for m in maps:
        m = torch.as_tensor(m)
        pad = (0, W - m.shape[-1], 0, H - m.shape[-2])
        if m.dtype == torch.bool:
            out.append(F.pad(m.to(torch.uint8), pad, value=int(value)).bool())
        else:
            out.append(F.pad(m, pad, value=float(value)))
    return torch.stack(out, 0)
