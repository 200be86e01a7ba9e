"""The rescaled partition-function form of finite-horizon soft value iteration (Ziebart's Z-space).

For deterministic dynamics and gamma = 1, Z_t = exp(V_t) obeys a *linear* recursion with no exp
or log per step. With a state reward r(s):

    Z_t(s) = exp(r(s)) * S_t(s),   S_t(s) = sum_{a available} Z_{t+1}(next_a(s)),   Z_t(g) = exp(r(g))
    pi_t(a|s) = Z_{t+1}(next_a(s)) / S_t(s)
    d_{t+1}(s') = Z_{t+1}(s') * sum_{(s, a) -> s'} d_t(s) / S_t(s)

and with a state-action reward r(s, a) (lattices: :class:`~deep_irl.mdp.StateLatticeMDP`,
:class:`~deep_irl.mdp.TabularMDP`) the weight exp(r(s, a)), computed once per plan, moves inside
the sum: Z_t(s) = sum_a exp(r(s, a)) Z_{t+1}(next_a(s)), Z_t(g) = 1.

Rescaling keeps numbers in range without any replanning. Every step divides Z_t by its per-map
maximum m_t, and every :data:`BLOCK` steps each state's Z is absorbed into a per-state float64
offset o(s), so Z is stored in units exp(L_t + o(s)). The recursion then carries edge weights
E_a(s) = exp(o(next_a(s)) - o(s)), bounded by the reward range because a state's value and its
successor's differ by at most one step's reward:

    Z_t(s) = w(s) sum_a E_a(s) Z_{t+1}(next_a(s)) / m_t,   pi_t(a|s) = E_a(s) Z_{t+1}(next_a(s)) w(s) / (Z_t(s) m_t)

A state can then fall behind its map's best by at most a block's worth of steps, whatever the
horizon (walled-off pockets, long dead ends, steep rewards), instead of T steps' worth.
:func:`plan` still checks every stored Z against a safe normal threshold and every edge weight for
overflow (|r| in the hundreds), and marks the maps that fail; the dispatcher
(:mod:`deep_irl.planning.soft_vi`) replans those alone and records them in
:attr:`PartitionPlan.fallback`.

The stored slices hold Y_t = m_t Z_t, Z_t before its division by m_t: the division is folded into
the next step's weights (step t - 1 multiplies by 1 / m_t, a per-map scalar), so a step is one pass
over the map that also finds the next divisor (and the range check's minimum) as a fused
reduction. The forward pass runs in q_t = d_t / Y_t, where m_t cancels the same way.

Each step is one fused weighted sum: the grid stencil kernels (:mod:`deep_irl.planning.grid_kernels`,
compiled into one loop per step where it pays, :mod:`deep_irl.planning.compiled`), the pose
lattice's kernels on the same kind of flat padded layout (:mod:`deep_irl.planning.lattice_kernels`,
one shifted view per motion primitive, one compiled loop per heading range; where compiled), or the
MDP's own ``expect_sum`` / ``push_weighted`` (an eager pose lattice: one multiply-add per
primitive; a tabular MDP: a gather).

Memory (:mod:`deep_irl.planning.checkpoints`): within a budget ``memory_gb`` the backward pass keeps
every k-th Z slice with its block's offsets (a checkpoint); the forward pass recomputes one
segment at a time from the checkpoint at its end, with the checkpoint's edge weights rebuilt from
its offsets (E_a(s) = base_a(s) exp(o(next_a(s)) - o(s)), one exp per edge per segment). The
result equals the stored recursion's to float rounding. ``probes`` (:class:`Probes`) are V_t at
given points, recorded by the backward pass itself (log Z at time-indexed starts, the values a
likelihood needs) whatever is kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP
from deep_irl.planning import compiled as ck
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning import lattice_kernels as lk
from deep_irl.planning import workspace as ws
from deep_irl.planning.bellman import MDPLike, is_state_reward
from deep_irl.planning.checkpoints import GIB, SegmentCache, checkpoint_stride, checkpoint_times
from deep_irl.planning.forward import forward
from deep_irl.planning.plan import Fallback, SoftPlan
from deep_irl.planning.starts import Probes, Starts, select_starts

# Smallest Z we trust: far above the subnormal range, with headroom for a few steps of decay.
_TINY = {torch.float32: 2.0**-100, torch.float64: 2.0**-1000}
# Steps per block of per-state offsets. Within a block a state's Z can drift from the map's
# best by at most ~K (log A + reward range) nats: 8 * (2.2 + 3.2) = 43 for the reward-scale-3
# benchmark maps, well inside float32's ~69 (the range check catches the rest).
BLOCK = 8
# Steps between the backward pass's checks whether any map is still in range (an early stop when
# none is; every step is still checked, at the end): a host sync, so not every step.
EARLY_STOP = 64


def applicable(mdp: MDPLike, reward: torch.Tensor, horizon: int | None, gamma: float) -> tuple[bool, str]:
    """Whether the partition form computes the same plan as log space (and why not)."""
    if horizon is None:
        return False, "discounted planning (E[V] is not linear in Z)"
    if gamma != 1.0:
        return False, "gamma != 1"
    if not isinstance(mdp, (GridMDP, TabularMDP, StateLatticeMDP)) or not mdp.deterministic:
        return False, "stochastic dynamics (E[V] is not linear in Z)"
    if isinstance(mdp, GridMDP) and not is_state_reward(mdp, reward):
        return False, "state-action reward on a grid (the stencil kernels take state rewards)"
    if reward.dtype not in _TINY:
        return False, f"dtype {reward.dtype}"
    return True, ""


def block_index(t: int, horizon: int) -> int:
    """The block of offsets Z_t is stored in (block 0 from T down to T - 8, then one per 8 steps)."""
    return 0 if t >= horizon - 1 else (horizon - 1 - t) // BLOCK


# ---------------------------------------------------------------------- the backward recursion
@dataclass
class _Cursor:
    """The recursion entering step ``t - 1``: Z_t (``zp``, a padded slice) in the units of block
    ``j`` (float64 offsets ``o``), that block's edge weights, and the goals' Z in its units."""

    t: int
    zp: torch.Tensor
    weights: torch.Tensor
    j: int
    o: torch.Tensor
    goal_ref: torch.Tensor | float = 0.0
    goal_block: torch.Tensor | None = None


@dataclass
class _Record:
    """What the backward pass records per step (small: (T + 1, B) or lists)."""

    norm: torch.Tensor  # (T + 1, B) the per-map divisor m_t of step t
    logscale: torch.Tensor  # (T + 1, B) float64 L_t
    block: list[int]  # block of Z_t
    block_of_step: list[int]  # block whose units step t reads Z_{t+1} in
    opened: dict[int, int] = field(default_factory=dict)  # block -> the step that opened it


class _Recursion:
    """One plan's constants, and backward steps from any :class:`_Cursor`.

    On a grid every per-cell tensor of the recursion is kept zero-padded and flattened per map,
    (B, P) with P = (H + 2)(W + 2) (edge weights (A, B, P), offsets (B, P) float64), each a
    tensor of its own: the layout of the fused kernels (:mod:`deep_irl.planning.grid_kernels`).
    A compiled pose lattice is kept the same way (``self.fused``), padded by ``mdp.margin``,
    P = K Hp Wp, with one weight plane per move, (M, B, Hp Wp) (:mod:`deep_irl.planning.lattice_kernels`);
    an eager one keeps the MDP's own (B, K, H, W) layout and operators.
    ``compile``: the setting (True, False or "auto"); ``self.compiled``: what it resolved to for
    this problem.
    """

    def __init__(self, mdp: MDPLike, reward: torch.Tensor, horizon: int, compile) -> None:
        self.mdp, self.T = mdp, horizon
        self.dtype = dtype = reward.dtype
        self.B = B = mdp.batch_size
        self.bshape = bshape = (B, *([1] * len(mdp.state_shape)))
        self.mask = mask = mdp.state_mask
        self.device = mask.device
        live = mask & ~mdp.terminal
        self.grid = grid = isinstance(mdp, GridMDP)
        pose_lattice = isinstance(mdp, StateLatticeMDP)
        self.compile = compile
        self.min_cells = ck.AUTO_MIN_LATTICE_CELLS if pose_lattice else ck.AUTO_MIN_CELLS
        self.compiled = ck.resolve(
            compile, mask.numel(), fused=grid or pose_lattice, min_cells=self.min_cells
        )
        # A pose lattice takes the fused kernels' flat layout only when they are compiled: eager,
        # the MDP's own operators are faster than the layout's eager kernels (15-35%, measured).
        self.lattice = lattice = pose_lattice and self.compiled
        self.fused = grid or lattice  # the flat padded layout of the fused kernels
        self.state_reward = state_reward = is_state_reward(mdp, reward)
        if state_reward:
            rmax = reward.masked_fill(~mask, float("-inf")).reshape(B, -1).amax(1)
            rmax = torch.where(torch.isfinite(rmax), rmax, torch.zeros_like(rmax))
            w = torch.exp(reward - rmax.view(bshape)).masked_fill(~mask, 0.0)
            self.w_live = w.masked_fill(mdp.terminal, 0.0)
            self.goal_log = reward.to(torch.float64) - rmax.to(torch.float64).view(
                bshape
            )  # log exp(r(g) - rmax)
            base = None if grid else (mdp.available & live.unsqueeze(1)).to(dtype)
            if lattice:  # the state weight of the source pose goes into the edge weights
                base = base * self.w_live.unsqueeze(1)
        else:
            # exp(r(s, a)) on the actions a live state can choose; a terminal state's arrival value is 0.
            avail = mdp.available & live.unsqueeze(1)
            # in one (B, A, *state) buffer (a pose lattice's is 42 MB at N = 128, K = 16, B = 8:
            # each fresh one cost some 40 ms of page faults here): exp(-inf - rmax) = 0 off them
            neg = reward.new_tensor(float("-inf"))
            base = torch.where(avail, reward, neg, out=ws.empty(reward.shape, dtype, self.device))
            rmax = base.reshape(B, -1).amax(1)
            rmax = torch.where(torch.isfinite(rmax), rmax, torch.zeros_like(rmax))
            base.sub_(rmax.view(B, *([1] * (base.dim() - 1)))).exp_()
            self.w_live = live.to(dtype)
            self.goal_log = -rmax.to(torch.float64).view(bshape).expand(mask.shape)
        self.has_goals = bool(mdp.terminal.any())
        self.rmax64 = rmax.to(torch.float64).view(bshape)
        # 0 on the states, +inf elsewhere: the range check's minimum runs over the states only.
        pen = torch.zeros(mask.shape, dtype=dtype, device=self.device).masked_fill(~mask, float("inf"))
        if grid:
            H, W = mdp.state_shape
            self.Wp = W + 2
            self.moves = tuple(mdp.moves)
            self.pad_shape = (B, H + 2, W + 2)
            self.slice_shape = (B, (H + 2) * (W + 2))  # stored flat: the kernels' layout
            # block 0: all offsets 0, E_a = the move weights, times the state weight w(s) of the
            # source cell (so that no kernel reads w: y(s) = sum_a E_a(s) Z(s + m_a))
            self.base = _flat(move_weights(mdp, dtype) * self.w_live)
            self.pen = _flat(pen, float("inf"))
            self.goal_log = _flat(self.goal_log)
            self.terminal = _flat(mdp.terminal, False)
            self.steps = gk.GridSteps(self.moves, self.Wp, self.has_goals, self.compiled, compile)
        elif lattice:
            K, H, W = mdp.state_shape
            m = self.margin = mdp.margin
            self.Wp = W + 2 * m
            self.pad_shape = (B, K, H + 2 * m, W + 2 * m)
            self.slice_shape = (B, K * (H + 2 * m) * (W + 2 * m))
            self.lmoves = lk.lattice_moves(mdp)
            self.geo = lk.geometry(self.lmoves, K)
            self.base = lk.move_planes(base, self.lmoves, m)  # block 0: E_i = the weights of move i
            self.pen = _flat_poses(pen, float("inf"), m)
            self.goal_log = _flat_poses(self.goal_log.expand(mask.shape), 0.0, m)
            self.terminal = _flat_poses(mdp.terminal, False, m)
            self.steps = self.lattice_steps(self.compiled, compile)
        else:
            self.base = base
            self.pen = pen
            self.terminal = mdp.terminal
            self.slice_shape = (B, *mdp.pad_states(mask[:1].to(dtype)).shape[1:])

    def lattice_steps(self, use_compiled: bool, mode) -> lk.LatticeSteps:
        """A lattice's step kernels, compiled or eager."""
        Hp, Wp = self.pad_shape[-2:]
        return lk.LatticeSteps(self.geo, Hp, Wp, self.margin, self.has_goals, use_compiled, mode)

    def flat_index(self, state: torch.Tensor) -> torch.Tensor:
        """Flat state indices in the kernels' flat padded layout (grids and lattices)."""
        if self.grid:
            W = self.mdp.state_shape[-1]
            return ((state // W) + 1) * self.Wp + (state % W) + 1
        _, H, W = self.mdp.state_shape
        Hp, Wp, m = self.pad_shape[-2], self.Wp, self.margin
        k, r, c = state // (H * W), (state // W) % H, state % W
        return (k * Hp + r + m) * Wp + c + m

    # ------------------------------------------------------------------ slices
    @property
    def slice_bytes(self) -> int:
        n = 1
        for s in self.slice_shape:
            n *= s
        return n * self.dtype.itemsize

    def interior(self, zp: torch.Tensor) -> torch.Tensor:
        """The (B, *state) interior of a padded slice (on a grid also of a flat (B, P) tensor)."""
        if self.grid:
            Hp, Wp = self.pad_shape[-2:]
            return zp.view(*zp.shape[:-1], Hp, Wp)[..., 1:-1, 1:-1]
        if self.lattice:
            K, Hp, Wp = self.pad_shape[1:]
            m = self.margin
            return zp.view(*zp.shape[:-1], K, Hp, Wp)[..., m : Hp - m, m : Wp - m]
        return _interior(self.mdp, zp)

    def offsets_view(self, o: torch.Tensor) -> torch.Tensor:
        """Offsets as (B, *state) (a grid keeps them flat and padded)."""
        return self.interior(o) if self.fused else o

    def flat(self, zp: torch.Tensor) -> torch.Tensor:
        """A grid slice as the kernels' flat (B, P) tensor (how a grid stores them)."""
        return zp

    def empty_slices(self, n: int) -> list[torch.Tensor]:
        """n slices with a zero border (every step writes the whole interior), each its own tensor:
        a compiled kernel then sees the same kind of input (no view of a shared store, storage
        offset 0) at every step, and never recompiles for it (:mod:`deep_irl.planning.compiled`)."""
        out = []
        for _ in range(n):
            x = ws.empty(self.slice_shape, self.dtype, self.device)
            if self.grid:  # what the kernels' range (rows 1..H, from (1, 1) to (H, W)) leaves out
                e = self.pad_shape[-1] + 1
                x[:, :e].zero_()
                x[:, -e:].zero_()
            elif self.lattice:  # per heading, what its range leaves out
                K, Hp, Wp = self.pad_shape[1:]
                e = self.margin * (Wp + 1)
                planes = x.view(-1, K, Hp * Wp)
                planes[..., :e].zero_()
                planes[..., Hp * Wp - e :].zero_()
            elif self.mdp.margin:
                m = self.mdp.margin
                for border in (x[..., :m, :], x[..., -m:, :], x[..., :, :m], x[..., :, -m:]):
                    border.zero_()
            out.append(x)
        return out

    def empty_weights(self) -> torch.Tensor:
        """An edge-weight buffer for the kernels (grids, lattices) to renew a block's weights
        into: zero where no kernel writes (the margin before and after each plane's range)."""
        x = ws.empty(self.base.shape, self.base.dtype, self.device)
        e = self.margin * (self.Wp + 1) if self.lattice else self.Wp + 1
        x[..., :e].zero_()
        x[..., -e:].zero_()
        return x

    def empty_offsets(self) -> torch.Tensor:
        """A flat offsets buffer (the kernels' path) for a block's opening to write: a grid's
        kernel writes its range, so the margin before and after it is zeroed here; a lattice's
        writes the whole layout."""
        o = ws.empty(self.slice_shape, torch.float64, self.device)
        if self.grid:
            e = self.Wp + 1
            o[:, :e].zero_()
            o[:, -e:].zero_()
        return o

    def zero_offsets(self) -> torch.Tensor:
        shape = self.slice_shape if self.fused else self.mask.shape
        return ws.zeros(shape, torch.float64, self.device)

    def top(self, zp: torch.Tensor) -> _Cursor:
        """The cursor at T: Z_T = 1 on the states (grid: 0 off them; other MDPs: 1 everywhere, as
        no weight reads non-states)."""
        z = self.interior(zp)
        if self.fused:
            zp.zero_()  # the pad columns too (the kernels read them, times a weight of 0)
            z.copy_(self.mask)
        else:
            z.fill_(1.0)
        goal_block = torch.exp(self.goal_log).masked_fill(~self.terminal, 0.0) if self.has_goals else None
        weights = ws.empty(self.base.shape, self.base.dtype, self.device).copy_(self.base)
        return _Cursor(self.T, zp, weights, 0, self.zero_offsets(), 0.0, goal_block)

    def resume(self, t: int, zp: torch.Tensor, o: torch.Tensor, rec: _Record) -> _Cursor:
        """The cursor at a checkpoint t (Y_t ``zp`` in the units of offsets ``o``): the edge
        weights and the goals' Z of its block rebuilt from the offsets."""
        if t == self.T:
            return self.top(zp)
        j = rec.block[t]
        goal_ref: torch.Tensor | float = 0.0
        goal_block = None
        if self.has_goals:
            goal_ref = rec.logscale[rec.opened[j] + 1].view(self._gshape) if j > 0 else 0.0
            goal_block = torch.exp(self.goal_log - o - goal_ref).masked_fill(~self.terminal, 0.0)
        return _Cursor(t, zp, self.weights_from_offsets(o), j, o, goal_ref, goal_block)

    @property
    def _gshape(self) -> tuple[int, ...]:
        return (self.B, 1) if self.fused else self.bshape

    def weights_from_offsets(self, o: torch.Tensor) -> torch.Tensor:
        """E_a(s) = base_a(s) exp(o(next_a(s)) - o(s)): the edge weights of a block with offsets o
        (what the in-place renewals of the backward pass arrive at, to float rounding)."""
        if self.grid:
            return gk.weights_from_offsets(self.base, o, self.moves, self.Wp)
        if self.lattice:
            Hp, Wp = self.pad_shape[-2:]
            return lk.weights_from_offsets(self.base, o, self.geo, Hp, Wp, self.margin)
        diff = self.mdp.expect(o) - o.unsqueeze(1)  # (B, A, *state)
        e = torch.exp(diff.masked_fill(self.base == 0, 0.0)).to(self.dtype)
        return e.mul_(self.base)

    # ------------------------------------------------------------------ steps
    def opens_block(self, t: int) -> bool:
        """Backward step t opens a block (its offsets absorb Z_{t+1}): every BLOCK steps below T - 1."""
        return t < self.T - 1 and (self.T - 1 - t) % BLOCK == 0

    def run(
        self,
        cur: _Cursor,
        t_stop: int,
        rec: _Record,
        slot: Callable[[int], torch.Tensor],
        *,
        main: bool = False,
        keep_offsets: Callable[[int], bool] = lambda j: False,
        offsets: dict[int, torch.Tensor] | None = None,
        probe: Callable[[int, torch.Tensor, torch.Tensor, torch.Tensor], None] | None = None,
        kept_weights: dict[int, torch.Tensor] | None = None,
    ) -> tuple[_Cursor, torch.Tensor | None]:
        """Backward steps t = cur.t - 1 .. t_stop from ``cur``, each Y_t written into ``slot(t)``.

        ``main``: the first pass (it also computes L_t with goals, checks the float range and stops
        early when every map is out of it; returns the per-map ``ok``); else a recomputation (the
        record's L_t are read). Offsets of the blocks opened here go into ``offsets`` when
        ``keep_offsets(j)``. ``probe(t, y_t, o, m_t)`` sees every new slice. ``kept_weights`` (the
        kernels' path): every block's edge weights are kept there by block, each in a buffer of
        its own, for the forward pass to read instead of renewing them back.
        """
        mdp, B, bshape, dtype = self.mdp, self.B, self.bshape, self.dtype
        grid, has_goals = self.fused, self.has_goals  # grid: the fused kernels' path
        weights, j, o = cur.weights, cur.j, cur.o
        zp, goal_ref, goal_block = cur.zp, cur.goal_ref, cur.goal_block
        ok = torch.ones(B, dtype=torch.bool, device=self.device) if main else None
        tiny = _TINY[dtype]
        # per map, the smallest Z_t on a state over the steps so far (checked at the end, and
        # every EARLY_STOP steps for an early stop when no map is in range any more)
        lowest = torch.ones(B, dtype=dtype, device=self.device)
        inv_m = rec.norm[cur.t].reciprocal()  # the stored Y_{t+1} = m_{t+1} Z_{t+1}
        spare = None  # where a block's renewed weights go (a buffer of its own per block when kept)
        if grid and kept_weights is None:
            spare = ws.zeros(weights.shape, weights.dtype, self.device)
        if kept_weights is not None:
            kept_weights[j] = weights
        if grid:
            steps = self.steps

        def finish(t: int, out: torch.Tensor, m: torch.Tensor, ratio: torch.Tensor) -> bool:
            """Step t done (Y_t in ``out``, divisor ``m``, min ratio ``ratio``): the record, the
            range check, the probe. False: every map is out of range already (stop early)."""
            rec.norm[t] = m
            rec.block[t] = rec.block_of_step[t] = j
            if main:
                if has_goals:  # the goal term reads L_{t+1} in the loop; else L is summed at the end
                    rec.logscale[t] = (
                        self.rmax64.view(B) + rec.logscale[t + 1] + torch.log(m).to(torch.float64)
                    )
                torch.minimum(lowest, ratio, out=lowest)
                if t % EARLY_STOP == 0 and not bool((ok & (lowest >= tiny)).any()):
                    return False
            if probe is not None:
                probe(t, self.interior(out), o, m)
            return True

        # Compiled grid steps without goals go GROUP at a time where a block's plain steps allow
        # (one call instead of GROUP: each call has a fixed cost, gk.GROUP); the rest one by one.
        G = gk.GROUP
        grouped = self.grid and steps.compiled and not has_goals
        t = cur.t - 1
        while t >= t_stop:
            new_block = self.opens_block(t)
            if grouped and t - G + 1 >= t_stop and not any(self.opens_block(t - i) for i in range(G)):
                outs = [slot(t - i) for i in range(G)]  # distinct: the ring has G + 1 slices
                ms, ratios = steps.back_steps(zp, weights, inv_m, self.pen, outs)
                for i in range(G):
                    if not finish(t - i, outs[i], ms[i], ratios[i]):
                        return cur, torch.zeros_like(ok)
                inv_m = ms[-1].reciprocal()
                zp = outs[-1]
                t -= G
                continue
            out = slot(t)
            zt = self.interior(out)
            if new_block:
                # A new block: absorb Z_{t+1} into per-state offsets, so that no state drifts out of
                # range however far it falls behind the map's best over the horizon.
                if grid:
                    o_new = self.empty_offsets()
                    if has_goals:  # the goals' term needs the new offsets first
                        steps.absorb(self.flat(zp), o, inv_m, o_new)
                        absorbing = ()
                    else:  # in the step's own pass
                        absorbing = (o, inv_m, o_new)
                    o = o_new
                else:
                    z_next = self.interior(zp)
                    pos = z_next > 0
                    o = torch.add(o, torch.log(torch.where(pos, z_next * inv_m.view(bshape), 1.0)))
                j += 1
                rec.opened[j] = t
                if offsets is not None and keep_offsets(j):
                    offsets[j] = o
                if has_goals:
                    goal_ref = rec.logscale[t + 1].view(self._gshape)
                    goal_block = torch.exp(self.goal_log - o - goal_ref).masked_fill(~self.terminal, 0.0)
            gfac = None
            if has_goals:
                # Terminal states hold exp(r(g)); in this step's units exp(rmax + L_{t+1} + o(g)).
                if grid:  # per map, (B,): a tensor of its own for the kernels
                    ref = goal_ref.view(B) if isinstance(goal_ref, torch.Tensor) else goal_ref
                    gfac = torch.exp(ref - rec.logscale[t + 1])
                else:
                    gfac = torch.exp(goal_ref - rec.logscale[t + 1].view(bshape))
            if grid:
                if new_block:
                    # E_new = E_old * Z_{t+1}(s + m_a) / Z_{t+1}(s) (= exp(o_new(s + m_a) - o_new(s))),
                    # and the step on Z_{t+1} = 1 (the states) in the new units, in one pass.
                    zf, of = self.flat(zp), self.flat(out)
                    if kept_weights is not None:
                        spare = self.empty_weights()
                    # The new weights' range is checked where the forward pass will walk them
                    # back (a weight below the normal floats would return with its rounding
                    # multiplied up); kept weights are read as they are, and an infinite or NaN
                    # one shows in m (y >= every weight), so in L_t's finiteness check.
                    check = main and kept_weights is None
                    m, ratio, wlow, whigh = steps.back_open(
                        zf, weights, spare, self.pen, goal_block, gfac, of, *absorbing, check=check
                    )
                    weights, spare = spare, weights
                    if kept_weights is not None:
                        kept_weights[j] = weights
                    if check:  # every weight a normal float (NaN/inf show in the max)
                        ok &= (wlow >= torch.finfo(dtype).tiny) & torch.isfinite(whigh)
                else:
                    m, ratio = steps.back_step(
                        self.flat(zp), weights, inv_m, self.pen, goal_block, gfac, self.flat(out)
                    )
            else:
                if new_block:
                    # E_new(s, a) = E_old(s, a) * Z_{t+1}(next_a(s)) / Z_{t+1}(s): no exp.
                    mdp.scale_by_successor(weights, zp, _inverse(self.interior(zp)), padded=True)
                    if main:
                        ok &= torch.isfinite(weights.reshape(B, -1).amax(1))
                    mdp.expect_sum(pos.to(dtype), weights, out=zt)
                else:
                    mdp.expect_sum(zp, weights, out=zt, padded=True)
                    zt.mul_(inv_m.view(bshape))
                if self.state_reward:
                    zt.mul_(self.w_live)
                if gfac is not None:
                    zt.add_((goal_block * gfac).to(dtype))
                m = zt.reshape(B, -1).amax(1)
                m = torch.where(m > 0, m, torch.ones_like(m))
                ratio = torch.add(zt, self.pen).reshape(B, -1).amin(1).div_(m)
            if not finish(t, out, m, ratio):
                return cur, torch.zeros_like(ok)  # every map is out of range already: stop early
            inv_m = m.reciprocal()
            zp = out
            t -= 1
        if main:
            ok &= lowest >= tiny
        return _Cursor(t_stop, zp, weights, j, o, goal_ref, goal_block), ok


# ---------------------------------------------------------------------- the stored state
@dataclass
class _Segment:
    """Z_t for t0 <= t <= t1 (padded slices), the offsets of their blocks, and the edge weights of
    step t0's block (where a forward pass over the segment starts)."""

    t0: int
    t1: int
    slices: dict[int, torch.Tensor]
    offsets: dict[int, torch.Tensor]
    weights: torch.Tensor


class ZState:
    """The partition-form recursion of one batch, all of it or its checkpoints (module docstring).

    ``zhat(t)`` (B, *state) is Z_t in units exp(logscale[t] + offsets of block[t]): a per-map log
    scale (B,) and per-state float64 offsets (B, *state) that change every :data:`BLOCK` steps,
    so V_t = log zhat + logscale[t] + offsets. ``norm[t]`` (B,) is the per-map divisor m_t of step
    t; the slices store Y_t = m_t Z_t (``padded(t)``, ``yhat(t)``: the divisor is folded into the
    next step's weights, so no step makes a second pass to divide), and ``zhat(t)`` divides.
    Step t reads Z_{t+1} in the units of ``block_of_step[t]``: ``zhat(t + 1)`` inside a block,
    and at a block's first step the states where Z_{t+1} > 0 (the new offsets absorb it).
    ``w_live`` = exp(r - max r) on live states for a state reward, the live-state indicator for a
    state-action reward. On a grid the slices are zero-padded by one cell (each step reads its
    successors' shifted views directly; the kernels read them flat, :meth:`_Recursion.flat`),
    and so are its weights and offsets; for the other MDPs the slices are padded by
    ``mdp.pad_states``. Off the states the slices hold 0 (1 at T on lattices and tables, where no
    weight reads them). ``stride``: None when every slice is kept, else the steps between
    checkpoints. ``block_weights``: every block's edge weights by block (the stored recursion on
    the kernels' path, where they fit the memory budget and the buffer pool), else None (the forward pass renews
    them back block by block).
    """

    def __init__(
        self,
        rec: _Record,
        recursion: _Recursion,
        stride: int | None,
        slices: dict[int, torch.Tensor],
        offsets: dict[int, torch.Tensor],
        last_w: torch.Tensor | None,
        block_weights: dict[int, torch.Tensor] | None = None,
    ) -> None:
        self.rec, self.recursion, self.stride = rec, recursion, stride
        self.block_weights = block_weights
        self.T = recursion.T
        self.w_live = recursion.w_live
        self.norm, self.logscale = rec.norm, rec.logscale
        self.inv_norm = rec.norm.reciprocal()
        self.block, self.block_of_step = rec.block, rec.block_of_step
        self._kept, self._kept_offsets = slices, offsets
        if stride is None:
            whole = _Segment(0, self.T, slices, offsets, last_w)
            self._cache = SegmentCache(self.T, None, lambda t0, t1: whole)
        else:
            self._cache = SegmentCache(self.T, stride, self._recompute)

    @property
    def segments(self) -> list[tuple[int, int]]:
        return self._cache.spans

    def segment(self, t: int) -> _Segment:
        """The segment holding step t (recomputed from its checkpoint when not in memory)."""
        return self._cache.get(t)

    def _recompute(self, t0: int, t1: int) -> _Segment:
        R, rec = self.recursion, self.rec
        store = R.empty_slices(t1 - t0)
        slices = {t1: self._kept[t1]}
        slices.update({t0 + i: store[i] for i in range(t1 - t0)})
        o1 = self._kept_offsets[rec.block[t1]] if t1 < self.T else None
        cur = R.resume(t1, self._kept[t1], o1, rec) if t1 < self.T else R.top(self._kept[t1])
        offsets = {cur.j: cur.o}
        with torch.no_grad():
            cur, _ = R.run(cur, t0, rec, slices.__getitem__, keep_offsets=lambda j: True, offsets=offsets)
        return _Segment(t0, t1, slices, offsets, cur.weights)

    def padded(self, t: int) -> torch.Tensor:
        """The stored slice of step t: Y_t = m_t Z_t, padded."""
        if t in self._kept:
            return self._kept[t]
        return self.segment(t).slices[t]

    def yhat(self, t: int) -> torch.Tensor:
        """Y_t = m_t Z_t (B, *state): a view of the stored slice."""
        return self.recursion.interior(self.padded(t))

    def zhat(self, t: int) -> torch.Tensor:
        """Z_t (B, *state) (a new tensor: Y_t / m_t)."""
        return self.yhat(t) * self.inv_norm[t].view(self.recursion.bshape)

    def offsets_of(self, t: int) -> torch.Tensor:
        """The float64 offsets Z_t is stored in units of (on a grid flat and padded, (B, P))."""
        j = self.block[t]
        if j in self._kept_offsets:
            return self._kept_offsets[j]
        return self.segment(t).offsets[j]

    def within_segment(self, t: int, n: int) -> bool:
        """Steps t .. t + n - 1 read the slices of one segment (its closing checkpoint included)."""
        return self.stride is None or self._cache.span_of(t)[1] >= t + n

    def opens(self, t: int) -> bool:
        """Step t opened its block (it read Z_{t+1} as 1 on the states)."""
        return self.block_of_step[t] != self.block[t + 1]

    def read(self, t: int) -> torch.Tensor:
        """Z_{t+1} as step t reads it (see the class docstring)."""
        if self.opens(t):
            y = self.yhat(t + 1)
            return (y > 0).to(y.dtype)
        return self.zhat(t + 1)

    def read_padded(self, mdp, t: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`read` as (x, scale) with Z_{t+1} = scale x: x padded by ``mdp.pad_states``
        (lattices and tables), scale (B,) or None for 1."""
        if self.opens(t):
            y = self.yhat(t + 1)
            return mdp.pad_states((y > 0).to(y.dtype)), None
        return self.padded(t + 1), self.inv_norm[t + 1]


class PartitionPlan(SoftPlan):
    """A partition-form plan (finite horizon, gamma = 1, deterministic dynamics).

    Attributes (besides :class:`SoftPlan`'s):
        z: the :class:`ZState`.
        fallback: the maps replanned alone (out of float range here), or None. Their values and
            visitations come from ``fallback.plan``.
    """

    method = "partition"

    def __init__(self, mdp, reward, horizon, z: ZState, compile: bool = False) -> None:
        super().__init__(mdp, reward, horizon, 1.0, horizon, compile=compile)
        self.z = z
        self.fallback: Fallback | None = None

    def _own_values(self, t: int) -> torch.Tensor:
        z, mask = self.z, self.mdp.state_mask
        bshape = (self.mdp.batch_size, *([1] * len(self.mdp.state_shape)))
        yt = z.yhat(t)
        # V_t = log Z_t + L_t + o = log Y_t + (L_t - log m_t) + o
        scale = z.logscale[t] - torch.log(z.norm[t]).to(torch.float64)
        units = scale.view(bshape) + z.recursion.offsets_view(z.offsets_of(t))
        v = torch.log(yt.masked_fill(~mask, 1.0)) + units.to(yt.dtype)
        return v.masked_fill(~mask, 0.0)

    def _step_values(self, t: int) -> torch.Tensor:
        v = self._own_values(t)
        if self.fallback is not None:
            v[self.fallback.maps] = self.fallback.plan.state_values(t).to(v.dtype)
        return v

    def visitation(
        self, starts: Starts, per_action: bool = False, *, tol=1e-10, max_iter=100_000, compile=False
    ):
        R = self.z.recursion
        use = (
            self.compile
            if compile is False
            else ck.resolve(compile, self.mdp.state_mask.numel(), R.fused, R.min_cells)
        )
        with torch.no_grad():
            out = _visitation(self, starts, per_action, use)
        if self.fallback is not None:
            maps, sub = self.fallback.maps, self.fallback.plan
            sub_starts = select_starts(starts, maps, self.mdp.batch_size)
            out[maps] = sub.visitation(sub_starts, per_action=per_action, compile=compile).to(out.dtype)
        return out


def move_weights(mdp: GridMDP, dtype: torch.dtype) -> torch.Tensor:
    """(A, B, H, W): 1 for a valid move (corner rule included), 0 else; the stay entry is the
    number of actions that leave the agent in place (1 + invalid ones with ``invalid="stay"``)."""
    st = gk.stencil(mdp, dtype)
    w = mdp.valid.transpose(0, 1).to(dtype)
    if st.stay_weight is not None:
        w[0] = st.stay_weight
    return w


def _flat(x: torch.Tensor, value: float | bool = 0.0, pad: int = 1) -> torch.Tensor:
    """(..., H, W) -> (..., (H + 2 pad)(W + 2 pad)): padded with zeros (or ``value``) by ``pad``
    cells, flattened: the fused kernels' layout (a tensor of its own, not a view; a lattice
    then merges its headings, :func:`_flat_poses`)."""
    H, W = x.shape[-2:]
    Hp, Wp = H + 2 * pad, W + 2 * pad
    out = ws.empty((*x.shape[:-2], Hp * Wp), x.dtype, x.device).fill_(value)
    out.view(*x.shape[:-2], Hp, Wp)[..., pad : Hp - pad, pad : Wp - pad].copy_(x)
    return out


def _flat_poses(x: torch.Tensor, value: float | bool, pad: int) -> torch.Tensor:
    """(B, K, H, W) -> (B, K Hp Wp): a lattice's per-pose tensor in the lattice kernels' layout."""
    return _flat(x, value, pad).view(x.shape[0], -1)


def _interior(mdp: MDPLike, xp: torch.Tensor) -> torch.Tensor:
    """The (…, *state) interior of a ``mdp.pad_states``-padded tensor (non-grid MDPs)."""
    m = mdp.margin
    return xp[..., m : xp.shape[-2] - m, m : xp.shape[-1] - m] if m else xp


def _inverse(z: torch.Tensor) -> torch.Tensor:
    """1 / z where z > 0, else 0."""
    return torch.where(z > 0, z.reciprocal(), torch.zeros_like(z))


def _step_bytes(recursion: _Recursion) -> float:
    """What the stored recursion keeps per step: a Z slice and (every :data:`BLOCK` steps) float64
    offsets."""
    s = recursion.slice_bytes
    return s + 8 * (s // recursion.dtype.itemsize) / BLOCK


def memory_stride(recursion: _Recursion, memory_gb: float | None) -> int | None:
    """The checkpoint stride for a budget: a step keeps what :func:`_step_bytes` says; a
    checkpoint a slice and its block's offsets."""
    s = recursion.slice_bytes
    cells = s // recursion.dtype.itemsize
    return checkpoint_stride(recursion.T, _step_bytes(recursion), s + 8 * cells, memory_gb, multiple=BLOCK)


def keeps_block_weights(recursion: _Recursion, memory_gb: float | None) -> bool:
    """Whether the stored recursion also keeps every block's edge weights (the kernels' path):
    where they fit the budget beside the slices, and the buffer pool too
    (:func:`deep_irl.planning.workspace.limit`: buffers beyond it are fresh in every plan, and
    faulting in a fresh buffer's pages costs more than renewing the weights, measured on a pose
    lattice). The forward pass then reads them instead of renewing the weights back at each
    block boundary, a pass that reads and writes every weight plane (some 8% of a plan's time
    on a 128 x 128 grid, measured)."""
    if not recursion.fused:
        return False
    blocks = recursion.T // BLOCK + 1
    w = recursion.base.numel() * recursion.base.element_size()
    need = (recursion.T + 1) * _step_bytes(recursion) + blocks * w
    cap = ws.limit() if memory_gb is None else min(ws.limit(), memory_gb * GIB)
    return need <= cap


def plan(
    mdp: MDPLike,
    reward: torch.Tensor,
    horizon: int,
    compile: bool | str = False,
    *,
    memory_gb: float | None = None,
    probes: Probes | None = None,
) -> tuple[PartitionPlan | None, torch.Tensor]:
    """Finite-horizon soft VI in rescaled Z-space.

    Returns ``(plan, ok)``: ``ok`` (B,) bool marks the maps whose every stored Z and every edge
    weight stayed in the float range; ``plan`` is None when no map did. Values and visitations of
    maps with ``ok == False`` are not to be used (the caller replans them). ``memory_gb``: the
    budget for kept slices (None: keep all); ``probes``: V_t to record (``plan.probed``).
    ``compile``: True, False or "auto" (:func:`deep_irl.planning.compiled.resolve`).
    """
    with torch.no_grad():
        return _plan(mdp, reward, horizon, compile, memory_gb, probes)


def _plan(mdp, reward, horizon, compile, memory_gb, probes):
    R = _Recursion(mdp, reward, horizon, compile)
    B, T = R.B, horizon
    rec = _Record(
        reward.new_ones((T + 1, B)),
        torch.zeros(T + 1, B, dtype=torch.float64, device=R.device),
        [0] * (T + 1),
        [0] * T,
    )
    stride = memory_stride(R, memory_gb)
    block_weights = {} if stride is None and keeps_block_weights(R, memory_gb) else None
    kept: dict[int, torch.Tensor] = {}
    kept_offsets: dict[int, torch.Tensor] = {}
    if stride is None:
        store = R.empty_slices(T + 1)
        kept = {t: store[t] for t in range(T + 1)}
        slot = kept.__getitem__
        keep_block = lambda j: True  # noqa: E731
    else:
        ckpt = set(checkpoint_times(T, stride))
        ring = R.empty_slices(gk.GROUP + 1)  # a group of steps writes distinct slices
        ckpt_blocks = {block_index(c, T) for c in ckpt}
        keep_block = ckpt_blocks.__contains__

        def slot(t: int) -> torch.Tensor:
            if t in ckpt:
                kept[t] = R.empty_slices(1)[0]
                return kept[t]
            return ring[t % len(ring)]

        kept[T] = R.empty_slices(1)[0]
    cur = R.top(kept[T])
    kept_offsets[0] = cur.o
    probe_fn, partial = _probe_recorder(R, probes)
    if probe_fn is not None:
        probe_fn(T, R.interior(kept[T]), cur.o, rec.norm[T])
    cur, ok = R.run(
        cur,
        0,
        rec,
        slot,
        main=True,
        keep_offsets=keep_block,
        offsets=kept_offsets,
        probe=probe_fn,
        kept_weights=block_weights,
    )
    if not R.has_goals:
        # L_t = sum_{t <= u < T} (rmax + log m_u): one reverse cumulative sum (fewer small ops per step).
        step_log = torch.log(rec.norm[:T]).to(torch.float64) + R.rmax64.view(1, B)
        rec.logscale[:T] = step_log.flip(0).cumsum(0).flip(0)
    # NaN compares False with everything, so test "all finite and >= tiny" positively, per map.
    ok = ok & torch.isfinite(rec.logscale).all(0)
    if not bool(ok.any()):
        return None, ok
    z = ZState(rec, R, stride, kept, kept_offsets, cur.weights if stride is None else None, block_weights)
    out = PartitionPlan(mdp, reward, horizon, z, compile=R.compiled)
    if probes is not None:
        out.probes, out.probed = probes, partial + rec.logscale[probes.time, probes.batch]
    return out, ok


def _probe_recorder(R: _Recursion, probes: Probes | None):
    """(probe(t, y_t, o, m_t), values): log Z_t + o = log y_t - log m_t + o at the probes of each
    step (L_t is added at the end); probes on non-states read -inf (y_t is 0 there)."""
    if probes is None:
        return None, None
    partial = torch.full((len(probes),), float("-inf"), dtype=torch.float64, device=R.device)
    shape = R.mdp.state_shape

    def probe(t: int, yt: torch.Tensor, o: torch.Tensor, m: torch.Tensor) -> None:
        idx = probes.at(t)
        if idx is None:
            return
        b, s = probes.batch[idx], probes.state[idx]
        where = (b, *torch.unravel_index(s, shape))
        lz = torch.log(yt[where].to(torch.float64)) - torch.log(m[b].to(torch.float64))
        partial[idx] = lz + R.offsets_view(o)[where]

    return probe, partial


# ---------------------------------------------------------------------- the forward pass
def _entering(starts: Starts) -> dict[int, torch.Tensor]:
    """The start entries by the step they enter at (indices into ``starts``), sorted once."""
    order = torch.argsort(starts.time, stable=True)
    uniq, counts = torch.unique_consecutive(starts.time[order], return_counts=True)
    ends = torch.cumsum(counts, 0).tolist()
    return {int(t): order[a:b] for t, a, b in zip(uniq.tolist(), [0, *ends[:-1]], ends, strict=False)}


def _visitation(plan: PartitionPlan, starts: Starts, per_action: bool, compile: bool) -> torch.Tensor:
    """Expected visitations for a partition-form plan (same result as the log-space pass).

    pi_t(a|s) = Z_{t+1}(next_a(s)) W_a(s) w(s) / (Z_t(s) m_t) (W_a: the edge weights of step t's
    block), so d_{t+1}(s') = Z_{t+1}(s') sum_{(s, a) -> s'} W_a(s) u(s) with u = d w / (Z_t m_t):
    one weighted predecessor sum per step, no exp or log. On a grid the pass runs in
    q_t = d_t / Y_t (Y_t = Z_t m_t, the stored slice): u = w q_t and q_{t+1} = p / m_{t+1} with p
    the predecessor sum, so Y cancels and a step is one fused stencil that also adds
    d_{t+1} = Y_{t+1} q_{t+1} to the total (:func:`grid_kernels.fwd_step`). Each segment starts
    from its own block's weights; inside it the weights are renewed back block by block
    (E_old = E_new Z(s) / Z(s + m_a)). The pass is linear in the start mass (signed masses are fine).
    """
    mdp, z = plan.mdp, plan.z
    R = z.recursion
    if not R.fused:
        return _visitation_successors(plan, starts, per_action)
    mode = "auto" if R.compile == "auto" else compile
    if compile == R.compiled:
        steps = R.steps
    elif R.lattice:
        steps = R.lattice_steps(compile, mode)
    else:
        steps = gk.GridSteps(R.moves, R.Wp, R.has_goals, compile, mode)
    B, dtype, T = mdp.batch_size, plan.reward.dtype, plan.horizon
    total = torch.zeros(R.slice_shape, dtype=dtype, device=mdp.device)
    q = [ws.zeros(R.slice_shape, dtype, mdp.device) for _ in range(2)]
    inv = [row.clone() for row in z.inv_norm]  # fresh (B,) tensors: one storage offset for the kernels
    entering = _entering(starts)
    flat_index = R.flat_index(starts.state)

    def inject(t: int, qt: torch.Tensor) -> None:
        """d_t += the start mass entering at t: q_t += w / Y_t, total += w."""
        idx = entering.get(t)
        if idx is None:
            return
        b, i = starts.batch[idx], flat_index[idx]
        w = starts.weight[idx].to(dtype)
        y = R.flat(z.padded(t))[b, i]
        total.index_put_((b, i), w, accumulate=True)
        qt.index_put_((b, i), torch.where(y > 0, w / y, torch.zeros_like(w)), accumulate=True)

    # the edge weights of step t's block: a segment's own, then walked back at each block boundary
    cur: dict = {"seg": None, "E": None}
    owned: list[torch.Tensor] = []  # two buffers to renew into, made at the first renewal

    def weights(t: int) -> torch.Tensor:
        if z.block_weights is not None:  # kept by the backward pass
            return z.block_weights[z.block_of_step[t]]
        seg = z.segment(t)
        if seg is not cur["seg"]:
            cur["seg"], cur["E"] = seg, seg.weights  # step t0's block (read only)
        elif z.block_of_step[t] != z.block_of_step[t - 1]:
            # Step t - 1 opened its block by absorbing Z_t: undo it (E_old = E_new Z(s) / Z(s + m_a)).
            if not owned:
                owned.extend(ws.zeros(R.base.shape, R.base.dtype, mdp.device) for _ in range(2))
            dst = owned[1] if cur["E"] is owned[0] else owned[0]
            steps.renew_back(cur["E"], R.flat(z.padded(t)), dst)
            cur["E"] = dst
        return cur["E"]

    sa = None
    if per_action:
        if R.lattice:  # one plane per move (lattice_kernels.action_mass)
            sa = torch.zeros_like(R.base)
        else:
            sa = torch.zeros((B, mdp.n_actions, *mdp.state_shape), dtype=dtype, device=mdp.device)
    G = gk.GROUP
    grouped = R.grid and steps.compiled and not per_action  # GROUP steps per call (gk.GROUP)
    scratch = R.empty_slices(G - 1) if grouped and T > G else []  # a group's intermediate q

    def plain_run(t: int) -> bool:
        """Steps t .. t + G - 1 can go in one call: none is the last or opens a block, all use
        step t's weights and segment, and no start mass enters before the last of them."""
        if t + G > T - 1 or not z.within_segment(t, G):
            return False
        b = z.block_of_step[t]
        return all(z.block_of_step[u] == b and not z.opens(u) for u in range(t, t + G)) and not any(
            (u + 1) in entering for u in range(t, t + G - 1)
        )

    now = 0
    inject(0, q[0])
    t = -1
    while t < T - 1:
        t += 1
        last = t == T - 1
        if last and not per_action:
            break
        E = weights(t)
        if grouped and plain_run(t):
            yns = [R.flat(z.padded(u + 1)) for u in range(t, t + G)]
            steps.fwd_steps(q[now], E, yns, inv[t + 1 : t + G + 1], scratch + [q[1 - now]], total)
            now = 1 - now
            t += G - 1
            inject(t + 1, q[now])
            continue
        if per_action:
            if R.lattice:
                yn = R.flat(z.padded(t + 1))
                steps.action_mass(q[now], E, yn, inv[t + 1], sa, z.opens(t))
            else:
                sa.add_(_grid_action_mass(plan, R, t, q[now], E))
            if last:
                break
        yn = R.flat(z.padded(t + 1))
        steps.fwd_step(q[now], E, yn, inv[t + 1], q[1 - now], total, z.opens(t))
        now = 1 - now
        inject(t + 1, q[now])
    if per_action and R.lattice:
        return lk.unplane(sa, R.lmoves, mdp.n_actions, mdp.state_shape, R.margin)
    return sa if per_action else R.interior(total)


def _grid_action_mass(plan: PartitionPlan, R: _Recursion, t: int, q: torch.Tensor, E: torch.Tensor):
    """d_t(s) pi_t(a|s) as (B, A, H, W) from q_t = d_t / Y_t: q(s) E_a(s) Z_{t+1}(s + m_a) (the
    edge weights carry w(s)), where the stay action itself has weight w(s) (its edge weight
    counts the invalid actions too) and (``invalid="stay"``) an invalid action stays put."""
    mdp, z = plan.mdp, plan.z
    H, W = mdp.state_shape
    qi = R.interior(q)
    z_next = z.read(t)
    zp = F.pad(z_next, (1, 1, 1, 1))
    nxt = torch.stack([zp[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in mdp.moves], 1)
    mass = nxt * R.interior(E).transpose(0, 1) * qi.unsqueeze(1)
    stay = qi * R.w_live * z_next * mdp.state_mask  # one action's worth of staying put
    mass[:, 0] = stay
    if mdp.invalid == "stay":  # an invalid action stays put: Z_{t+1}(s), weight w(s)
        mass = torch.where(mdp.valid, mass, stay.unsqueeze(1))
    return mass


def _visitation_successors(plan: PartitionPlan, starts: Starts, per_action: bool) -> torch.Tensor:
    """The forward pass on tables: the MDP's ``push_weighted`` per step, with the
    edge weights renewed at each block boundary from the stored Z (the inverse of the backward
    pass's renewal: W_old(s, a) = W_new(s, a) Z(s) / Z(next_a(s))), starting each segment from its
    own block's weights."""
    mdp, z = plan.mdp, plan.z
    w_live = z.w_live
    bshape = (mdp.batch_size, *([1] * len(mdp.state_shape)))
    dtype = plan.reward.dtype
    shape = mdp.state_mask.shape
    ubuf = torch.empty(shape, dtype=dtype, device=mdp.device)
    buf = mdp.pad_states(torch.zeros(shape, dtype=dtype, device=mdp.device))
    inv = mdp.pad_states(torch.zeros(shape, dtype=dtype, device=mdp.device))
    state_reward = not plan.state_action_reward
    # Per action: m_t(s, a) = u_t(s) W_a(s) Z_{t+1}(next_a(s)); W is constant within a block, so
    # sum u_t(s) Z_{t+1}(next_a(s)) over the block's steps and weight the sum once at its end.
    cur: dict = {"seg": None, "weights": None, "acc": None}
    total_sa = None
    d_bufs = [torch.empty(shape, dtype=dtype, device=mdp.device) for _ in range(2)]  # d_next, alternately

    def flush():
        nonlocal total_sa
        if cur["acc"] is None:
            return
        part = cur["acc"].mul_(cur["weights"])
        total_sa = part if total_sa is None else total_sa.add_(part)
        cur["acc"] = torch.zeros_like(cur["weights"])

    def step(t, d, need_next):
        m = None
        seg = z.segment(t)
        if seg is not cur["seg"]:
            if per_action:
                flush()
            cur["seg"], cur["weights"] = seg, seg.weights.clone()
            if per_action and cur["acc"] is None:
                cur["acc"] = torch.zeros_like(cur["weights"])
        elif z.block_of_step[t] != z.block_of_step[t - 1]:
            if per_action:
                flush()
            # Step t - 1 opened block block_of_step[t - 1] by absorbing zhat[t]: undo it.
            yt = z.yhat(t)
            _interior(mdp, inv).copy_(_inverse(yt))
            mdp.scale_by_successor(cur["weights"], inv, yt, padded=True)
        weights = cur["weights"]
        z_next, scale = z.read_padded(mdp, t)
        # u = d w / (Z_t m_t) = d w / Y_t (Y_t is 0 off the states, where d is 0)
        yt = z.yhat(t)
        u = torch.div(d, yt.clamp_min(torch.finfo(dtype).tiny), out=ubuf)
        if state_reward:
            u.mul_(w_live)  # (state-action rewards: terminal states already have no weights)
        if scale is not None:
            u.mul_(scale.view(bshape))  # Z_{t+1} = scale * z_next: fold the scale into u
        if per_action:
            mdp.accumulate_successor(cur["acc"], u, z_next, padded=True)
            if t == plan.horizon - 1:
                flush()
                m = total_sa
        d_next = None
        if need_next:
            pushed = mdp.push_weighted(u, weights, out=buf)
            d_next = torch.mul(pushed, _interior(mdp, z_next), out=d_bufs[t % 2])
        return d_next, m

    return forward(mdp, starts, dtype, plan.horizon, step, per_action=per_action)
