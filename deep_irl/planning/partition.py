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

Each step is one fused weighted sum: the grid stencil kernels (:mod:`deep_irl.planning.grid_kernels`)
or the MDP's own ``expect_sum`` / ``push_weighted`` (one multiply-add per motion primitive on a
state lattice, a gather on a tabular MDP).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.bellman import MDPLike, is_state_reward
from deep_irl.planning.forward import forward
from deep_irl.planning.plan import Fallback, SoftPlan
from deep_irl.planning.starts import Starts, select_starts

# Smallest Z we trust: far above the subnormal range, with headroom for a few steps of decay.
_TINY = {torch.float32: 2.0**-100, torch.float64: 2.0**-1000}
# Steps per block of per-state offsets. Within a block a state's Z can drift from the map's
# best by at most ~K (log A + reward range) nats: 8 * (2.2 + 3.2) = 43 for the reward-scale-3
# benchmark maps, well inside float32's ~69 (the range check catches the rest).
BLOCK = 8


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


@dataclass
class ZState:
    """The stored partition-form recursion of one batch.

    ``zhat[t]`` (B, *state) is Z_t in units exp(logscale[t] + offsets[block[t]]): a per-map log
    scale (B,) and per-state float64 offsets (B, *state) that change every :data:`BLOCK` steps, so
    V_t = log zhat[t] + logscale[t] + offsets[block[t]]. ``norm[t]`` (B,) is the per-map divisor
    m_t of step t. Step t reads Z_{t+1} in the units of ``block_of_step[t]``: ``zhat[t + 1]``
    inside a block, and at a block's first step the states where Z_{t+1} > 0 (the new offsets
    absorb it: o_new = o_old + log zhat[t + 1]). ``w_live`` = exp(r - max r) on live states for a
    state reward, the live-state indicator for a state-action reward. ``last_w``: the edge weights
    of the last block (step 0's), (A, B, H, W) for a grid (the move weights of
    :func:`move_weights` times exp(o(s + m_a) - o(s))), (B, A, *state) for
    the other MDPs (exp(r(s, a) - max r) for a state-action reward, or 1 for a state reward, on
    the actions a live state can choose, times exp(o(next_a(s)) - o(s))); both passes renew the
    weights from block to block by ratios of the absorbed Z (:func:`grid_kernels.renew_weights`,
    ``scale_by_successor``), never from the offsets with an exp.
    On a grid ``zhat[t]`` are the interiors of a store zero-padded by one cell (each step reads
    its successors' shifted views directly). For the other MDPs ``zhat[t]`` are interior views of
    a zero-padded store (``mdp.pad_states``) and hold 1 instead of 0 off the states (no weight reads them; a forward pass can divide by
    Z_t without a guard).
    """

    zhat: list[torch.Tensor]
    w_live: torch.Tensor
    norm: torch.Tensor
    logscale: torch.Tensor
    offsets: list[torch.Tensor]
    block: list[int]
    block_of_step: list[int]
    last_w: torch.Tensor
    padded: list[torch.Tensor] | None = None

    def read_padded(self, mdp, t: int) -> torch.Tensor:
        """:meth:`read` zero-padded by ``mdp.pad_states`` (lattices and tables)."""
        if self.block_of_step[t] != self.block[t + 1]:
            return mdp.pad_states((self.zhat[t + 1] > 0).to(self.zhat[t + 1].dtype))
        return self.padded[t + 1]

    def read(self, t: int) -> torch.Tensor:
        """Z_{t+1} as step t reads it (see the class docstring)."""
        z = self.zhat[t + 1]
        if self.block_of_step[t] != self.block[t + 1]:
            return (z > 0).to(z.dtype)
        return z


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
        units = z.logscale[t].view(bshape).to(torch.float64) + z.offsets[z.block[t]]
        v = torch.log(z.zhat[t].masked_fill(~mask, 1.0)) + units.to(z.zhat[t].dtype)
        return v.masked_fill(~mask, 0.0)

    def _step_values(self, t: int) -> torch.Tensor:
        v = self._own_values(t)
        if self.fallback is not None:
            v[self.fallback.maps] = self.fallback.plan.state_values(t).to(v.dtype)
        return v

    def visitation(
        self, starts: Starts, per_action: bool = False, *, tol=1e-10, max_iter=100_000, compile=False
    ):
        out = _visitation(self, starts, per_action, compile or self.compile)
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


def _interior(mdp: MDPLike, xp: torch.Tensor) -> torch.Tensor:
    """The (…, *state) interior of a ``mdp.pad_states``-padded tensor (non-grid MDPs)."""
    m = mdp.margin
    return xp[..., m : xp.shape[-2] - m, m : xp.shape[-1] - m] if m else xp


def _inverse(z: torch.Tensor) -> torch.Tensor:
    """1 / z where z > 0, else 0."""
    return torch.where(z > 0, z.reciprocal(), torch.zeros_like(z))


def plan(
    mdp: MDPLike, reward: torch.Tensor, horizon: int, compile: bool = False
) -> tuple[PartitionPlan | None, torch.Tensor]:
    """Finite-horizon soft VI in rescaled Z-space.

    Returns ``(plan, ok)``: ``ok`` (B,) bool marks the maps whose every stored Z and every edge
    weight stayed in the float range; ``plan`` is None when no map did. Values and visitations of
    maps with ``ok == False`` are not to be used (the caller replans them).
    """
    dtype = reward.dtype
    B = mdp.batch_size
    bshape = (B, *([1] * len(mdp.state_shape)))
    mask = mdp.state_mask
    live = mask & ~mdp.terminal
    grid = isinstance(mdp, GridMDP)
    state_reward = is_state_reward(mdp, reward)
    action_w = None
    if state_reward:
        rmax = reward.masked_fill(~mask, float("-inf")).reshape(B, -1).amax(1)
        rmax = torch.where(torch.isfinite(rmax), rmax, torch.zeros_like(rmax))
        w = torch.exp(reward - rmax.view(bshape)).masked_fill(~mask, 0.0)
        w_live = w.masked_fill(mdp.terminal, 0.0)
        goal_log = reward.to(torch.float64) - rmax.to(torch.float64).view(bshape)  # log exp(r(g) - rmax)
        if not grid:
            action_w = (mdp.available & live.unsqueeze(1)).to(dtype)
    else:
        # exp(r(s, a)) on the actions a live state can choose; a terminal state's arrival value is 0.
        avail = mdp.available & live.unsqueeze(1)
        rmax = reward.masked_fill(~avail, float("-inf")).reshape(B, -1).amax(1)
        rmax = torch.where(torch.isfinite(rmax), rmax, torch.zeros_like(rmax))
        sa_shape = (B, 1, *([1] * len(mdp.state_shape)))
        action_w = torch.where(avail, torch.exp(reward - rmax.view(sa_shape)), torch.zeros_like(reward))
        w_live = live.to(dtype)
        goal_log = -rmax.to(torch.float64).view(bshape).expand(mask.shape)
    has_goals = bool(mdp.terminal.any())
    rmax64 = rmax.to(torch.float64).view(bshape)

    tiny = _TINY[dtype]
    zhat: list[torch.Tensor] = [None] * (horizon + 1)  # type: ignore[list-item]
    if grid:
        value_step = gk.maybe_compiled(gk.z_value_step, compile)
        not_state = ~mask
        moves = tuple(mdp.moves)
        weights = move_weights(mdp, dtype)  # block 0: all offsets 0, E_a = the move weights; renewed in place
        # Z_t is stored zero-padded by one cell, so each step reads its successors' shifted views
        # directly (no per-step pad); zhat[t] are the interiors.
        H, W = mdp.state_shape
        grid_store = torch.empty((horizon + 1, B, H + 2, W + 2), dtype=dtype, device=mask.device)
        for border in (
            grid_store[..., :1, :],
            grid_store[..., -1:, :],
            grid_store[..., :1],
            grid_store[..., -1:],
        ):
            border.zero_()
        grid_padded = [grid_store[t] for t in range(horizon + 1)]
        zhat = [p[:, 1:-1, 1:-1] for p in grid_padded]
        zhat[horizon].copy_(mask)
    else:
        # Z_t is stored padded (zeros off the map), so each step reads its successors' shifted
        # views directly; the edge weights are renewed in place at each block.
        padded_shape = mdp.pad_states(mask[:1].to(dtype)).shape[1:]
        store = torch.empty((horizon + 1, B, *padded_shape), dtype=dtype, device=mask.device)
        mg = mdp.margin
        if mg:  # zero the border only: every step writes the whole interior
            for border in (store[..., :mg, :], store[..., -mg:, :], store[..., :, :mg], store[..., :, -mg:]):
                border.zero_()
        padded = [store[t] for t in range(horizon + 1)]
        zhat = [_interior(mdp, p) for p in padded]
        zhat[horizon].fill_(1.0)  # Z_T = 1 (non-states hold 1 too: nothing reads them, see ZState)
        weights = action_w
        not_state = (~mask).to(dtype)
        scratch = torch.empty(mask.shape, dtype=dtype, device=mask.device)
    logscale = torch.zeros(horizon + 1, B, dtype=torch.float64, device=mask.device)
    norm = reward.new_ones((horizon + 1, B))  # the per-map divisor m_t applied at step t
    offsets = [torch.zeros(mask.shape, dtype=torch.float64, device=mask.device)]
    block = [0] * (horizon + 1)
    block_of_step = [0] * horizon
    # The goals' Z in the units of the current block at its first step: exp(r(g) - rmax - o(g) - L_ref).
    goal_ref = 0.0
    goal_block = torch.exp(goal_log).masked_fill(~mdp.terminal, 0.0) if has_goals else None
    ok = torch.ones(B, dtype=torch.bool, device=mask.device)
    smallest = []  # per step and map, the smallest Z on a state (checked once at the end)
    for t in range(horizon - 1, -1, -1):
        j = block[t + 1]
        z_next = zhat[t + 1]
        z_next_padded = grid_padded[t + 1] if grid else None
        new_block = t < horizon - 1 and (horizon - 1 - t) % BLOCK == 0
        if new_block:
            # A new block: absorb Z_{t+1} into per-state offsets, so that no state drifts out of
            # range however far it falls behind the map's best over the horizon.
            pos = z_next > 0
            o = torch.add(offsets[j], torch.log(torch.where(pos, z_next, 1.0)))  # float64 + float32
            offsets.append(o)
            j = len(offsets) - 1
            if grid:
                # E_new = E_old * Z_{t+1}(s + m_a) / Z_{t+1}(s) (= exp(o_new(s + m_a) - o_new(s))).
                gk.renew_weights(weights, z_next, _inverse(z_next), moves)
                ok &= torch.isfinite(weights.amax((0, 2, 3)))  # E >= 0: NaN/inf show in the max
            else:
                # E_new(s, a) = E_old(s, a) * Z_{t+1}(next_a(s)) / Z_{t+1}(s): no exp.
                mdp.scale_by_successor(weights, padded[t + 1], _inverse(z_next), padded=True)
                ok &= torch.isfinite(weights.reshape(B, -1).amax(1))  # W >= 0: NaN/inf show in the max
            z_next = pos.to(dtype)
            if grid:
                z_next_padded = F.pad(z_next, (1, 1, 1, 1))
            if has_goals:
                goal_ref = logscale[t + 1].view(bshape)
                goal_block = torch.exp(goal_log - o - goal_ref).masked_fill(~mdp.terminal, 0.0)
        block_of_step[t] = j
        goal_term = None
        if has_goals:
            # Terminal states hold exp(r(g)); in this step's units exp(rmax + L_{t+1} + o(g)).
            goal_term = (goal_block * torch.exp(goal_ref - logscale[t + 1].view(bshape))).to(dtype)
        if grid:
            y, m, low = value_step(z_next_padded, w_live, goal_term, not_state, moves, weights, zhat[t])
        else:
            y = scratch
            if new_block:
                mdp.expect_sum(z_next, weights, out=y)
            else:
                mdp.expect_sum(padded[t + 1], weights, out=y, padded=True)
            if state_reward:
                y.mul_(w_live)
            if goal_term is not None:
                y.add_(goal_term)
            m = y.reshape(B, -1).amax(1)
            m = torch.where(m > 0, m, torch.ones_like(m))
            # Z_t = Y_t / m_t on the states and 1 elsewhere, in one pass into the padded store.
            y = torch.addcmul(not_state, y, m.reciprocal().view(bshape), out=zhat[t])
            low = y.amin(tuple(range(1, y.ndim)))  # (non-states: 1, never below a state's max)
        norm[t] = m
        if has_goals:  # the goal term reads L_{t+1} in the loop; else L is summed once below
            logscale[t] = rmax64.view(B) + logscale[t + 1] + torch.log(m).to(torch.float64)
        zhat[t] = y
        block[t] = j
        smallest.append(low)
        if t % 16 == 0 and not bool((ok & (torch.stack(smallest) >= tiny).all(0)).any()):
            return None, torch.zeros_like(ok)  # every map is out of range already: stop early

    if not has_goals:
        # L_t = sum_{t <= u < T} (rmax + log m_u): one reverse cumulative sum (fewer small ops per step).
        step_log = torch.log(norm[:horizon]).to(torch.float64) + rmax64.view(1, B)
        logscale[:horizon] = step_log.flip(0).cumsum(0).flip(0)
    # NaN compares False with everything, so test "all finite and >= tiny" positively, per map.
    ok = ok & (torch.stack(smallest) >= tiny).all(0) & torch.isfinite(logscale).all(0)
    if not bool(ok.any()):
        return None, ok
    z = ZState(
        zhat,
        w_live,
        norm,
        logscale,
        offsets,
        block,
        block_of_step,
        weights,
        None if grid else padded,
    )
    return PartitionPlan(mdp, reward, horizon, z, compile=compile), ok


def _visitation(plan: PartitionPlan, starts: Starts, per_action: bool, compile: bool) -> torch.Tensor:
    """Expected visitations for a partition-form plan (same result as the log-space pass).

    pi_t(a|s) = Z_{t+1}(next_a(s)) W_a(s) w(s) / (Z_t(s) m_t) (W_a: the edge weights of step t's
    block), so d_{t+1}(s') = Z_{t+1}(s') sum_{(s, a) -> s'} W_a(s) u(s) with u = d w / (Z_t m_t):
    one weighted predecessor sum per step, no exp or log.
    """
    if not isinstance(plan.mdp, GridMDP):
        return _visitation_successors(plan, starts, per_action)
    mdp, z = plan.mdp, plan.z
    zhat, w_live = z.zhat, z.w_live
    bshape = (mdp.batch_size, *([1] * len(mdp.state_shape)))
    dtype = zhat[0].dtype
    moves = tuple(mdp.moves)
    weights = z.last_w.clone()  # step 0's block; renewed in place towards block 0
    rev = gk.reverse_weights(weights, moves)
    visit_step = gk.maybe_compiled(gk.z_visit_step, compile)
    H, W = mdp.state_shape
    u_padded = zhat[0].new_zeros((mdp.batch_size, H + 2, W + 2))  # scratch for u, zero border

    def step(t, d, need_next):
        nonlocal rev
        norm = z.norm[t].view(bshape)
        z_next = z.read(t)
        if t > 0 and z.block_of_step[t] != z.block_of_step[t - 1]:
            # Step t - 1 opened its block by absorbing zhat[t]: undo it (E_old = E_new Z(s) / Z(s + m_a)).
            gk.renew_weights(weights, _inverse(zhat[t]), zhat[t], moves)
            rev = gk.reverse_weights(weights, moves)
        if not per_action:
            return visit_step(d, zhat[t], z_next, w_live, norm, moves, rev, u_padded), None
        u = d * w_live / torch.where(zhat[t] > 0, zhat[t] * norm, torch.ones_like(zhat[t]))
        # (B, A, *state): Z_{t+1} of each move's target times its edge weight
        zp = F.pad(z_next, (1, 1, 1, 1))
        nxt = torch.stack([zp[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in moves], 1)
        w_sa = weights.transpose(0, 1).clone()
        w_sa[:, 0] = mdp.state_mask.to(dtype)  # per action: stay itself has weight 1
        nxt = nxt * w_sa
        if mdp.invalid == "stay":  # an invalid action stays put: Z_{t+1}(s), weight 1
            nxt = torch.where(mdp.valid, nxt, z_next.unsqueeze(1) * mdp.state_mask.unsqueeze(1))
        d_next = visit_step(d, zhat[t], z_next, w_live, norm, moves, rev, u_padded) if need_next else None
        return d_next, u.unsqueeze(1) * nxt

    return forward(mdp, starts, dtype, plan.horizon, step, per_action=per_action)


def _visitation_successors(plan: PartitionPlan, starts: Starts, per_action: bool) -> torch.Tensor:
    """The forward pass on lattices and tables: the MDP's ``push_weighted`` per step, with the
    edge weights renewed at each block boundary from the stored Z (the inverse of the backward
    pass's renewal: W_old(s, a) = W_new(s, a) Z(s) / Z(next_a(s)))."""
    mdp, z = plan.mdp, plan.z
    zhat, w_live = z.zhat, z.w_live
    bshape = (mdp.batch_size, *([1] * len(mdp.state_shape)))
    dtype = zhat[0].dtype
    ubuf = torch.empty_like(zhat[0])
    weights = z.last_w.clone()  # step 0's block; renewed in place towards block 0
    buf = mdp.pad_states(torch.zeros_like(zhat[0]))
    inv = mdp.pad_states(torch.zeros_like(zhat[0]))
    state_reward = not plan.state_action_reward
    # Per action: m_t(s, a) = u_t(s) W_a(s) Z_{t+1}(next_a(s)); W is constant within a block, so
    # sum u_t(s) Z_{t+1}(next_a(s)) over the block's steps and weight the sum once at its end.
    acc = torch.zeros_like(weights) if per_action else None
    total_sa = torch.zeros_like(weights) if per_action else None
    d_bufs = [torch.empty_like(zhat[0]), torch.empty_like(zhat[0])]  # d_next, alternately

    def flush():
        total_sa.addcmul_(acc, weights)
        acc.zero_()

    def step(t, d, need_next):
        m = None
        if t > 0 and z.block_of_step[t] != z.block_of_step[t - 1]:
            if per_action:
                flush()
            # Step t - 1 opened block block_of_step[t - 1] by absorbing zhat[t]: undo it.
            _interior(mdp, inv).copy_(_inverse(zhat[t]))
            mdp.scale_by_successor(weights, inv, zhat[t], padded=True)
        z_next = z.read_padded(mdp, t)
        # u = d w / (Z_t m_t) (Z_t is 1 off the states, where d is 0)
        u = torch.div(d, zhat[t], out=ubuf).div_(z.norm[t].view(bshape))
        if state_reward:
            u.mul_(w_live)  # (state-action rewards: terminal states already have no weights)
        if per_action:
            mdp.accumulate_successor(acc, u, z_next, padded=True)
            if t == plan.horizon - 1:
                flush()
                m = total_sa
        d_next = None
        if need_next:
            pushed = mdp.push_weighted(u, weights, out=buf)
            d_next = torch.mul(pushed, _interior(mdp, z_next), out=d_bufs[t % 2])
        return d_next, m

    return forward(mdp, starts, dtype, plan.horizon, step, per_action=per_action)
