"""Kinematic state lattices as transition operators: poses (heading k, row r, col c) on a batch of
maps, joined by motion primitives (:mod:`deep_irl.mdp.primitives`).

Semantics (docs/car_lattice.md states the same rules):

* States are poses (k, r, c), state shape (K, H, W), flat index (k * H + r) * W + c.
* Action a at heading k is the a-th primitive of the file that starts at heading k (file order);
  headings with fewer primitives leave the last actions unavailable. With ``stay=True`` one more
  action (the last) keeps the pose.
* A primitive is **available** at (k, r, c) when every one of its swept cells (r + dr, c + dc) is
  on the map and passable (:func:`deep_irl.mdp.primitives.swept_cells`: every cell the segments
  between its consecutive poses touch); it leads to (end heading, r + dr_end, c + dc_end).
* ``goals`` (B, K, H, W) are terminal poses; ``goal_cells`` (B, H, W) terminal cells, any heading.
  A terminal state collects its state reward on arrival and nothing after.
* **States** (``state_mask``) are the passable poses from which the car can keep driving: a pose
  whose every primitive sequence runs into a wall after finitely many steps (a dead end with no
  terminal on the way) is removed, iteratively, together with the primitives that lead into it.
  Without this a finite-horizon plan would hold V = -inf there. With ``stay`` every passable pose
  is a state.

The operators are translation-invariant: :meth:`expect` gathers the end pose's value through one
shifted view per primitive and :meth:`push` scatters mass back through the same shifts; no
per-state Python and no S x S matrix.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from deep_irl.mdp.moves import batched_mask
from deep_irl.mdp.primitives import PrimitiveSet


class StateLatticeMDP:
    """A batch of maps with a primitive set: the (K, H, W) pose lattice of a car-like robot.

    Args:
        passable: bool (H, W) or (B, H, W).
        primitives: a :class:`~deep_irl.mdp.primitives.PrimitiveSet`.
        goals: optional bool (K, H, W) or (B, K, H, W): terminal poses.
        goal_cells: optional bool (H, W) or (B, H, W): terminal cells (every heading).
        stay: add a *stay* action (the last action index).

    Attributes:
        available: bool (B, A, K, H, W): the actions that may be chosen (on states only).
        terminal, state_mask: bool (B, K, H, W).
        choice_mask: available on live states, a dummy action 0 elsewhere (the planner's rule).
    """

    def __init__(
        self,
        passable: torch.Tensor,
        primitives: PrimitiveSet,
        goals: torch.Tensor | None = None,
        goal_cells: torch.Tensor | None = None,
        stay: bool = False,
    ) -> None:
        passable = batched_mask(passable, "StateLatticeMDP")
        if not isinstance(primitives, PrimitiveSet) or len(primitives) == 0:
            raise TypeError("StateLatticeMDP: primitives must be a non-empty PrimitiveSet")
        B, H, W = passable.shape
        K = primitives.n_headings
        dev = passable.device
        self.primitives = primitives
        self.passable = passable
        self.stay = bool(stay)
        self._margin = primitives.margin
        n_prim_actions = primitives.table.shape[1]
        self._n_actions = n_prim_actions + int(self.stay)
        # (k, a) -> primitive, as Python lists: the operators loop over primitives, not states.
        self._moves: list[tuple[int, int, int, int, int, int]] = []  # (k, a, p, k_end, dr, dc)
        for k in range(K):
            for a in range(n_prim_actions):
                p = int(primitives.table[k, a])
                if p >= 0:
                    dr, dc = (int(v) for v in primitives.end_offset[p])
                    self._moves.append((k, a, p, int(primitives.end[p]), dr, dc))
        terminal = torch.zeros(B, K, H, W, dtype=torch.bool, device=dev)
        if goals is not None:
            g = torch.as_tensor(goals, device=dev)
            if g.dtype != torch.bool:
                raise TypeError(f"StateLatticeMDP: goals must be a bool tensor, got {g.dtype}")
            g = g.unsqueeze(0) if g.ndim == 3 else g
            if g.shape != (B, K, H, W):
                raise ValueError(
                    f"StateLatticeMDP: goals must be (B, K, H, W) = {(B, K, H, W)}, got {tuple(g.shape)}"
                )
            terminal |= g
        if goal_cells is not None:
            g = torch.as_tensor(goal_cells, device=dev)
            if g.dtype != torch.bool:
                raise TypeError(f"StateLatticeMDP: goal_cells must be a bool tensor, got {g.dtype}")
            g = g.unsqueeze(0) if g.ndim == 2 else g
            if g.shape != (B, H, W):
                raise ValueError(
                    f"StateLatticeMDP: goal_cells must be (B, H, W) = {(B, H, W)}, got {tuple(g.shape)}"
                )
            terminal |= g.unsqueeze(1)
        if bool((terminal & ~passable.unsqueeze(1)).any()):
            raise ValueError("StateLatticeMDP: a goal lies on an impassable cell; goals must be passable")
        self.terminal = terminal
        # Geometric availability: all swept cells on the map and passable.
        swept_ok = self._swept_ok(passable)  # (B, P, H, W)
        avail = torch.zeros(B, self._n_actions, K, H, W, dtype=torch.bool, device=dev)
        for k, a, p, _, _, _ in self._moves:
            avail[:, a, k] = swept_ok[:, p] & passable
        if self.stay:
            avail[:, -1] = passable.unsqueeze(1)
        # Viability: drop poses that can only run into dead ends, and the primitives into them.
        state = passable.unsqueeze(1).expand(B, K, H, W).clone()
        while True:
            target_ok = self._gather(state, fill=False)  # (B, A, K, H, W) end pose is a state
            ok = avail & target_ok
            keep = state & (terminal | ok.any(1))
            if torch.equal(keep, state):
                break
            state = keep
        self.state_mask = state
        self.terminal = terminal & state
        self.available = ok & (state & ~self.terminal).unsqueeze(1)
        if self.stay:
            self.available[:, -1] = state & ~self.terminal
        self.n_available = self.available.sum(1)
        live = (self.state_mask & ~self.terminal).unsqueeze(1)
        first = (torch.arange(self._n_actions, device=dev) == 0).view(1, -1, 1, 1, 1)
        self.choice_mask = (self.available & live) | (~live & first)
        self._blocked = ~self.available  # cached: the operators mask with it every step

    def dead_end_maps(self) -> list[int]:
        """The maps that have passable cells but no state: every pose on them is a dead end."""
        has_cell = self.passable.reshape(self.batch_size, -1).any(1)
        has_state = self.state_mask.reshape(self.batch_size, -1).any(1)
        return [int(b) for b in (has_cell & ~has_state).nonzero().flatten().tolist()]

    def dead_end_reason(self, b: int) -> str:
        """Why map ``b`` has no state, in words (for the messages of the layers above)."""
        p = self.primitives
        n = int(self.passable[b].sum())
        reverse = "" if p.reverse.any() else ", and none of them reverses"
        return (
            f"no pose can keep driving: in every heading, each of its {n} passable cells is a dead end for "
            f"the {len(p)} primitives of {p.source} (every primitive sequence from it runs into an impassable "
            f"cell or off the map within a few steps: the free space is narrower than these primitives need "
            f"to turn round, a {p.turning_radius:g} m turning radius, {p.margin} cells of reach{reverse})"
        )

    # ------------------------------------------------------------------ shape and device
    @property
    def batch_size(self) -> int:
        return self.state_mask.shape[0]

    @property
    def n_actions(self) -> int:
        return self._n_actions

    @property
    def n_headings(self) -> int:
        return self.state_mask.shape[1]

    @property
    def state_shape(self) -> tuple[int, ...]:
        return tuple(self.state_mask.shape[1:])

    @property
    def n_states(self) -> int:
        K, H, W = self.state_shape
        return K * H * W

    @property
    def device(self) -> torch.device:
        return self.state_mask.device

    @property
    def deterministic(self) -> bool:
        return True

    def to(self, device: torch.device | str) -> StateLatticeMDP:
        """A copy of this MDP on ``device``."""
        return self.select(torch.arange(self.batch_size, device=self.device), device=device)

    def select(
        self, index: Sequence[int] | torch.Tensor, device: torch.device | str | None = None
    ) -> StateLatticeMDP:
        """The sub-batch of maps ``index`` (optionally on ``device``): the per-map tensors sliced,
        nothing recomputed (maps are independent, so availability and viability carry over)."""
        index = torch.as_tensor(index, device=self.device, dtype=torch.long)
        dev = self.device if device is None else torch.device(device)
        out = StateLatticeMDP.__new__(StateLatticeMDP)
        out.__dict__.update(self.__dict__)
        for name in (
            "passable",
            "terminal",
            "state_mask",
            "available",
            "n_available",
            "choice_mask",
            "_blocked",
        ):
            setattr(out, name, getattr(self, name)[index].to(dev))
        return out

    # ------------------------------------------------------------------ geometry
    def _pad(self, x: torch.Tensor, value: float | bool = 0.0) -> torch.Tensor:
        m = self._margin
        if x.dtype == torch.bool:
            return F.pad(x.to(torch.uint8), (m, m, m, m), value=int(value)).bool()
        return F.pad(x, (m, m, m, m), value=float(value))

    def _view(self, xp: torch.Tensor, dr: int, dc: int) -> torch.Tensor:
        """out[..., r, c] = x[..., r + dr, c + dc] from a padded x."""
        H, W = self.passable.shape[-2:]
        m = self._margin
        return xp[..., m + dr : m + dr + H, m + dc : m + dc + W]

    def _swept_ok(self, passable: torch.Tensor) -> torch.Tensor:
        """bool (B, P, H, W): every swept cell of primitive p from (r, c) on the map and passable."""
        pp = self._pad(passable, False)
        out = []
        for cells in self.primitives.swept:
            ok = torch.ones_like(passable)
            for dr, dc in cells.tolist():
                ok = ok & self._view(pp, dr, dc)
            out.append(ok)
        return torch.stack(out, 1)

    def _gather(self, x: torch.Tensor, fill) -> torch.Tensor:
        """x (B, K, H, W) -> (B, A, K, H, W): x at each action's end pose (``fill`` off the map).
        Entries of (heading, action) pairs without a primitive are undefined: callers mask them
        with ``available`` (False there)."""
        B, K, H, W = x.shape
        out = x.new_empty((B, self._n_actions, K, H, W))
        xp = self._pad(x, fill)
        for k, a, _, k_end, dr, dc in self._moves:
            out[:, a, k] = self._view(xp[:, k_end], dr, dc)
        if self.stay:
            out[:, -1] = x
        return out

    # ------------------------------------------------------------------ operators
    def expect(self, values: torch.Tensor) -> torch.Tensor:
        """V at each action's end pose as (B, A, K, H, W) for values (B, K, H, W); 0 where
        unavailable (a select, not a product: an unreachable end may hold -inf)."""
        return self._gather(values, 0.0).masked_fill_(self._blocked, 0.0)

    def push(self, mass: torch.Tensor) -> torch.Tensor:
        """The adjoint of :meth:`expect`: mass (B, A, K, H, W) on (s, a) -> end-pose mass (B, K, H, W)."""
        B, A, K, H, W = mass.shape
        m = mass.masked_fill(self._blocked, 0.0)
        out = self._pad(torch.zeros(B, K, H, W, dtype=mass.dtype, device=mass.device), 0.0)
        for k, a, _, k_end, dr, dc in self._moves:
            self._view(out[:, k_end], dr, dc).add_(m[:, a, k])
        out = self._view(out, 0, 0)
        if self.stay:
            out = out + m[:, -1]
        return out

    # ------------------------------------------------------------------ fused weighted operators
    @property
    def margin(self) -> int:
        """Cells of padding :meth:`pad_states` adds on each side (the primitives' reach)."""
        return self._margin

    def pad_states(self, x: torch.Tensor, value: float = 0.0) -> torch.Tensor:
        """(..., H, W) -> (..., H + 2 margin, W + 2 margin), ``value`` off the map."""
        return self._pad(x, value)

    def expect_sum(
        self,
        values: torch.Tensor,
        weights: torch.Tensor,
        *,
        out: torch.Tensor | None = None,
        padded: bool = False,
    ) -> torch.Tensor:
        """sum_a weights(s, a) * values(end pose of a) as (B, K, H, W): ``(weights * expect(values)).sum(1)``
        without the (B, A, K, H, W) product, one fused multiply-add per primitive.

        ``weights`` (B, A, K, H, W) must be 0 where an action is unavailable (the partition form's
        edge weights are), since unavailable entries read whatever lies at the shifted position.
        ``padded``: ``values`` is already :meth:`pad_states`-padded with zeros (saves a copy per
        call); ``out``: write the result there.
        """
        xp = values if padded else self._pad(values, 0.0)
        x = self._view(xp, 0, 0)
        if out is None:
            out = x.new_empty(x.shape)
        started = [False] * self.n_headings
        for k, a, _, k_end, dr, dc in self._moves:
            src = self._view(xp[:, k_end], dr, dc)
            if started[k]:
                out[:, k].addcmul_(weights[:, a, k], src)
            else:
                torch.mul(weights[:, a, k], src, out=out[:, k])
                started[k] = True
        for k in range(self.n_headings):
            if not started[k]:
                out[:, k].zero_()
        if self.stay:
            out.addcmul_(weights[:, -1], x)
        return out

    def push_weighted(
        self, mass: torch.Tensor, weights: torch.Tensor, *, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The adjoint of :meth:`expect_sum`: ``push(weights * mass[:, None])`` for a state mass
        (B, K, H, W), one fused multiply-add per primitive into the end poses (same ``weights``
        rule). ``out``: a padded (B, K, H + 2 margin, W + 2 margin) buffer to accumulate in (it is
        zeroed first); the result is its interior view."""
        if out is None:
            out = self._pad(torch.zeros_like(mass), 0.0)
        else:
            out.zero_()
        for k, a, _, k_end, dr, dc in self._moves:
            self._view(out[:, k_end], dr, dc).addcmul_(weights[:, a, k], mass[:, k])
        res = self._view(out, 0, 0)
        if self.stay:
            res.addcmul_(weights[:, -1], mass)
        return res

    def accumulate_successor(
        self, acc: torch.Tensor, mass: torch.Tensor, values: torch.Tensor, *, padded: bool = False
    ) -> torch.Tensor:
        """In place: acc(s, a) += mass(s) * values(end pose of a) for (B, A, K, H, W) ``acc`` and
        (B, K, H, W) ``mass`` and ``values`` (``padded`` as in :meth:`expect_sum`); entries of
        unavailable actions are meaningless (multiply by weights that are 0 there)."""
        vp = values if padded else self._pad(values, 0.0)
        for k, a, _, k_end, dr, dc in self._moves:
            acc[:, a, k].addcmul_(mass[:, k], self._view(vp[:, k_end], dr, dc))
        if self.stay:
            acc[:, -1].addcmul_(mass, self._view(vp, 0, 0))
        return acc

    def scale_by_successor(
        self, weights: torch.Tensor, num: torch.Tensor, den: torch.Tensor, *, padded: bool = False
    ) -> torch.Tensor:
        """In place: weights(s, a) *= num(end pose of a) * den(s), for (B, A, K, H, W) weights
        and (B, K, H, W) ``num`` (``padded`` as in :meth:`expect_sum`) and ``den``. The partition
        form renews its edge weights this way when it changes per-state units (no exp)."""
        npad = num if padded else self._pad(num, 0.0)
        for k, a, _, k_end, dr, dc in self._moves:
            weights[:, a, k].mul_(self._view(npad[:, k_end], dr, dc)).mul_(den[:, k])
        if self.stay:
            weights[:, -1].mul_(self._view(npad, 0, 0)).mul_(den)
        return weights

    # ------------------------------------------------------------------ sparse access
    def flat_index(self, k: torch.Tensor, r: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """Flat state index (k * H + r) * W + c."""
        _, H, W = self.state_shape
        return (k * H + r) * W + c

    def unflatten(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(k, r, c) of flat state indices."""
        _, H, W = self.state_shape
        return state // (H * W), (state // W) % H, state % W

    def action_targets(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per (heading, action): end heading, dr, dc as long (K, A) tensors (0 where no primitive)."""
        K = self.n_headings
        kk = torch.zeros(K, self._n_actions, dtype=torch.long)
        dr = torch.zeros_like(kk)
        dc = torch.zeros_like(kk)
        for k in range(K):
            kk[k] = k
        for k, a, _, k_end, r, c in self._moves:
            kk[k, a], dr[k, a], dc[k, a] = k_end, r, c
        return kk.to(self.device), dr.to(self.device), dc.to(self.device)

    def successors_at(self, batch: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Next state of each action at (batch, flat state) and its probability: both (N, A, 1).
        Unavailable actions point at the state itself with probability 0."""
        _, H, W = self.state_shape
        k, r, c = self.unflatten(state)
        kk, dr, dc = self.action_targets()
        avail = self.available.reshape(self.batch_size, self._n_actions, -1)[batch, :, state]  # (N, A)
        nk, nr, nc = kk[k], r.unsqueeze(1) + dr[k], c.unsqueeze(1) + dc[k]
        nxt = (nk * H + nr.clamp(0, H - 1)) * W + nc.clamp(0, W - 1)
        nxt = torch.where(avail, nxt, state.unsqueeze(1))
        return nxt.unsqueeze(-1), avail.to(torch.float64).unsqueeze(-1)

    def primitive_index(self) -> np.ndarray:
        """(K, A) primitive of each (heading, action), -1 for none and for *stay*."""
        K = self.n_headings
        out = np.full((K, self._n_actions), -1, dtype=np.int64)
        out[:, : self.primitives.table.shape[1]] = self.primitives.table
        return out
