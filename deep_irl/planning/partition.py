"""The rescaled partition-function form of finite-horizon soft value iteration (Ziebart's Z-space).

For deterministic dynamics, gamma = 1 and a state reward, Z_t = exp(V_t) obeys a *linear*
recursion with no exp or log per step:

    Z_t(s) = exp(r(s)) * S_t(s),   S_t(s) = sum_{a available} Z_{t+1}(next_a(s)),   Z_t(g) = exp(r(g))
    pi_t(a|s) = Z_{t+1}(next_a(s)) / S_t(s)
    d_{t+1}(s') = Z_{t+1}(s') * sum_{(s, a) -> s'} d_t(s) / S_t(s)

Rescaling keeps numbers in range without any replanning. Every step divides Z_t by its per-map
maximum m_t, and every :data:`BLOCK` steps (grids) each cell's Z is absorbed into a per-cell
float64 offset o(s), so Z is stored in units exp(L_t + o(s)). The recursion then carries edge
weights E_a(s) = exp(o(s + m_a) - o(s)), bounded by the reward range because neighbouring values
differ by at most one step's reward:

    Z_t(s) = w(s) sum_a E_a(s) Z_{t+1}(s + m_a) / m_t,   pi_t(a|s) = E_a(s) Z_{t+1}(s + m_a) w(s) / (Z_t(s) m_t)

A cell can then fall behind its map's best by at most a block's worth of steps, whatever the
horizon (walled-off pockets, long dead ends, steep rewards), instead of T steps' worth.
:func:`plan` still checks every stored Z against a safe normal threshold and every edge weight for
overflow (|r| in the hundreds), and marks the maps that fail; the dispatcher
(:mod:`deep_irl.planning.soft_vi`) replans those alone and records them in
:attr:`PartitionPlan.fallback`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.bellman import MDPLike
from deep_irl.planning.forward import forward
from deep_irl.planning.plan import Fallback, SoftPlan
from deep_irl.planning.starts import Starts, select_starts

# Smallest Z we trust: far above the subnormal range, with headroom for a few steps of decay.
_TINY = {torch.float32: 2.0**-100, torch.float64: 2.0**-1000}
# Steps per block of per-cell offsets (grids). Within a block a cell's Z can drift from the map's
# best by at most ~K (log A + reward range) nats: 8 * (2.2 + 3.2) = 43 for the reward-scale-3
# benchmark maps, well inside float32's ~69 (the range check catches the rest).
BLOCK = 8


def applicable(mdp: MDPLike, reward: torch.Tensor, horizon: int | None, gamma: float) -> tuple[bool, str]:
    """Whether the partition form computes the same plan as log space (and why not)."""
    if horizon is None:
        return False, "discounted planning (E[V] is not linear in Z)"
    if gamma != 1.0:
        return False, "gamma != 1"
    if not isinstance(mdp, (GridMDP, TabularMDP)) or not mdp.deterministic:
        return False, "stochastic dynamics (E[V] is not linear in Z)"
    if reward.ndim != len(mdp.state_shape) + 1:
        return False, "state-action reward"
    if reward.dtype not in _TINY:
        return False, f"dtype {reward.dtype}"
    return True, ""


@dataclass
class ZState:
    """The stored partition-form recursion of one batch.

    ``zhat[t]`` (B, *state) is Z_t in units exp(logscale[t] + offsets[block[t]]): a per-map log
    scale (B,) and per-cell float64 offsets (B, *state) that change every :data:`BLOCK` steps, so
    V_t = log zhat[t] + logscale[t] + offsets[block[t]]. ``norm[t]`` (B,) is the per-map divisor
    m_t of step t. Step t reads Z_{t+1} in the units of ``block_of_step[t]``: ``zhat[t + 1]``
    inside a block, and at a block's first step the cells where Z_{t+1} > 0 (the new offsets
    absorb it: o_new = o_old + log zhat[t + 1]). ``w_live`` = exp(r - max r) on live cells,
    ``valid_w`` (A, B, *state) the move weights (None for non-grid MDPs, which use one block).
    """

    zhat: list[torch.Tensor]
    w_live: torch.Tensor
    norm: torch.Tensor
    logscale: torch.Tensor
    offsets: list[torch.Tensor]
    block: list[int]
    block_of_step: list[int]
    valid_w: torch.Tensor | None

    def read(self, t: int) -> torch.Tensor:
        """Z_{t+1} as step t reads it (see the class docstring)."""
        z = self.zhat[t + 1]
        if self.block_of_step[t] != self.block[t + 1]:
            return (z > 0).to(z.dtype)
        return z


class PartitionPlan(SoftPlan):
    """A partition-form plan (finite horizon, gamma = 1, deterministic, state reward).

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
    rmax = reward.masked_fill(~mask, float("-inf")).reshape(B, -1).amax(1)
    rmax = torch.where(torch.isfinite(rmax), rmax, torch.zeros_like(rmax))
    w = torch.exp(reward - rmax.view(bshape)).masked_fill(~mask, 0.0)
    w_live = w.masked_fill(mdp.terminal, 0.0)
    grid = isinstance(mdp, GridMDP)
    if grid:
        valid_w = move_weights(mdp, dtype)
        value_step = gk.maybe_compiled(gk.z_value_step, compile)
        moves = tuple(mdp.moves)
    else:
        valid_w = None
    has_goals = bool(mdp.terminal.any())
    w_goal = w.masked_fill(~mdp.terminal, 0.0) if has_goals else None
    rmax64 = rmax.to(torch.float64).view(bshape)

    tiny = _TINY[dtype]
    zhat: list[torch.Tensor] = [None] * (horizon + 1)  # type: ignore[list-item]
    zhat[horizon] = mask.to(dtype)
    logscale = torch.zeros(horizon + 1, B, dtype=torch.float64, device=mask.device)
    norm = reward.new_ones((horizon + 1, B))  # the per-map divisor m_t applied at step t
    offsets = [torch.zeros(mask.shape, dtype=torch.float64, device=mask.device)]
    block = [0] * (horizon + 1)
    block_of_step = [0] * horizon
    weights = gk.edge_weights(offsets[0], valid_w, moves) if grid else None
    ok = torch.ones(B, dtype=torch.bool, device=mask.device)
    smallest = []  # per step and map, the smallest Z on a passable cell (checked once at the end)
    for t in range(horizon - 1, -1, -1):
        j = block[t + 1]
        z_next = zhat[t + 1]
        if grid and t < horizon - 1 and (horizon - 1 - t) % BLOCK == 0:
            # A new block: absorb Z_{t+1} into per-cell offsets, so that no cell drifts out of
            # range however far it falls behind the map's best over the horizon.
            pos = z_next > 0
            o = offsets[j] + torch.log(torch.where(pos, z_next, torch.ones_like(z_next))).to(torch.float64)
            offsets.append(o)
            j = len(offsets) - 1
            z_next = pos.to(dtype)
            weights = gk.edge_weights(o, valid_w, moves)
            ok &= torch.isfinite(weights).flatten(2).all(2).all(0)
        block_of_step[t] = j
        goal_term = None
        if has_goals:
            # Terminal cells hold exp(r(g)); in this step's units exp(rmax + L_{t+1} + o(g)).
            off = logscale[t + 1].view(bshape) + offsets[j]
            goal_term = (w_goal.to(torch.float64) * torch.exp(-off)).to(dtype)
        if grid:
            y, m, low = value_step(z_next, w_live, goal_term, mask, moves, weights)
        else:
            y = w_live * mdp.expect(z_next).sum(1)
            if goal_term is not None:
                y = y + goal_term
            m = y.reshape(B, -1).amax(1)
            m = torch.where(m > 0, m, torch.ones_like(m))
            y = y / m.view(bshape)
            low = y.masked_fill(~mask, 1.0).reshape(B, -1).amin(1)
        norm[t] = m
        logscale[t] = rmax64.view(B) + logscale[t + 1] + torch.log(m).to(torch.float64)
        zhat[t] = y
        block[t] = j
        smallest.append(low)
        if t % 16 == 0 and not bool((ok & (torch.stack(smallest) >= tiny).all(0)).any()):
            return None, torch.zeros_like(ok)  # every map is out of range already: stop early

    # NaN compares False with everything, so test "all finite and >= tiny" positively, per map.
    ok = ok & (torch.stack(smallest) >= tiny).all(0) & torch.isfinite(logscale).all(0)
    if not bool(ok.any()):
        return None, ok
    z = ZState(zhat, w_live, norm, logscale, offsets, block, block_of_step, valid_w)
    return PartitionPlan(mdp, reward, horizon, z, compile=compile), ok


def _visitation(plan: PartitionPlan, starts: Starts, per_action: bool, compile: bool) -> torch.Tensor:
    """Expected visitations for a partition-form plan (same result as the log-space pass).

    pi_t(a|s) = Z_{t+1}(s + m_a) E_a(s) / S_t(s) and, on live cells, S_t = Z_t m_t / w, so
    d_{t+1}(s') = Z_{t+1}(s') sum_{(s, a) -> s'} E_a(s) d_t(s) w(s) / (Z_t(s) m_t): one weighted
    predecessor sum per step, no exp or log.
    """
    mdp, z = plan.mdp, plan.z
    zhat, w_live = z.zhat, z.w_live
    bshape = (mdp.batch_size, *([1] * len(mdp.state_shape)))
    grid = isinstance(mdp, GridMDP)
    dtype = zhat[0].dtype
    weights, weights_block, rev = None, None, None
    if grid:
        visit_step = gk.maybe_compiled(gk.z_visit_step, compile)
        moves = tuple(mdp.moves)

    def step(t, d, need_next):
        nonlocal weights, weights_block, rev
        norm = z.norm[t].view(bshape)
        z_next = z.read(t)
        if grid:
            j = z.block_of_step[t]
            if weights_block != j:
                weights, weights_block = gk.edge_weights(z.offsets[j], z.valid_w, moves), j
                rev = gk.reverse_weights(weights, moves)
        if grid and not per_action:
            return visit_step(d, zhat[t], z_next, w_live, norm, moves, rev), None
        u = d * w_live / torch.where(zhat[t] > 0, zhat[t] * norm, torch.ones_like(zhat[t]))
        if grid:
            # (B, A, *state): Z_{t+1} of each move's target times its edge weight
            H, W = mdp.state_shape
            zp = F.pad(z_next, (1, 1, 1, 1))
            nxt = torch.stack([zp[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in moves], 1)
            w_sa = weights.transpose(0, 1).clone()
            w_sa[:, 0] = mdp.state_mask.to(dtype)  # per action: stay itself has weight 1
            nxt = nxt * w_sa
            if mdp.invalid == "stay":  # an invalid action stays put: Z_{t+1}(s), weight 1
                nxt = torch.where(mdp.valid, nxt, z_next.unsqueeze(1) * mdp.state_mask.unsqueeze(1))
        else:
            nxt = mdp.expect(z_next)
        m = u.unsqueeze(1) * nxt if per_action else None
        d_next = None
        if need_next:
            if grid:
                d_next = visit_step(d, zhat[t], z_next, w_live, norm, moves, rev)
            else:
                d_next = z_next * mdp.push(u.unsqueeze(1).expand_as(nxt))
        return d_next, m

    return forward(mdp, starts, dtype, plan.horizon, step, per_action=per_action)
