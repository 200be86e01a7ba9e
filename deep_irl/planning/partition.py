"""The rescaled partition-function form of finite-horizon soft value iteration (Ziebart's Z-space).

For deterministic dynamics, gamma = 1 and a state reward, Z_t = exp(V_t) obeys a *linear*
recursion with no exp or log per step:

    Z_t(s) = exp(r(s)) * S_t(s),   S_t(s) = sum_{a available} Z_{t+1}(next_a(s)),   Z_t(g) = exp(r(g))
    pi_t(a|s) = Z_{t+1}(next_a(s)) / S_t(s)
    d_{t+1}(s') = Z_{t+1}(s') * sum_{(s, a) -> s'} d_t(s) / S_t(s)

Rescaling keeps numbers in range: every step divides Z_t by its per-map maximum, and every few
steps the cells of walled-off pockets (components other than a map's largest) by their pocket's
maximum (a pocket has fewer paths, so its Z falls behind the rest of the map by a factor that
grows with T; components never exchange mass, so they can be scaled independently). The logs of
the scales are kept, so values are exact.

What rescaling cannot fix is range *within* a component: a cell whose value is more than ~70
(float32) below its component's best underflows, and the policy there becomes 0/0. :func:`plan`
checks every stored Z of every passable cell against a safe normal threshold and marks the maps
where any falls below; the dispatcher (:mod:`deep_irl.planning.soft_vi`) replans those alone and
records them in :attr:`PartitionPlan.fallback`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.bellman import MDPLike
from deep_irl.planning.cache import mdp_cache
from deep_irl.planning.forward import forward
from deep_irl.planning.plan import Fallback, SoftPlan
from deep_irl.planning.starts import Starts, select_starts

# Smallest Z we trust: far above the subnormal range, with headroom for a few steps of decay.
_TINY = {torch.float32: 2.0**-100, torch.float64: 2.0**-1000}
# Steps between per-component rescales (each step can shrink a pocket by at most ~A * e^{dr}).
_COMPONENT_EVERY = 4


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


def component_labels(mdp: GridMDP) -> tuple[torch.Tensor, int]:
    """Global connected-component ids (B, H, W) of passable cells (-1 elsewhere) and their count.

    Uses scipy.ndimage.label with the 4-neighbourhood for both connectivities: a diagonal move
    needs both orthogonal neighbours passable, so its two cells are 4-connected anyway.
    """
    cache = mdp_cache(mdp)
    if "labels" in cache:
        return cache["labels"]
    from scipy import ndimage

    structure = ndimage.generate_binary_structure(2, 1)
    passable = mdp.state_mask.cpu().numpy()
    out = np.full(passable.shape, -1, dtype=np.int64)
    offset = 0
    for b in range(passable.shape[0]):
        lab, n = ndimage.label(passable[b], structure=structure)
        out[b] = np.where(lab > 0, lab - 1 + offset, -1)
        offset += n
    result = (torch.from_numpy(out).to(mdp.device), offset)
    cache["labels"] = result
    return result


def secondary_cells(mdp: GridMDP) -> tuple[torch.Tensor, torch.Tensor, int] | None:
    """The cells outside each map's largest connected component (walled-off pockets): their flat
    indices into (B * H * W), their pocket id (0..n-1) and the number of pockets; None without any.

    Only these need their own rescaling: the per-map maximum already normalises the rest.
    """
    cache = mdp_cache(mdp)
    if "secondary" in cache:
        return cache["secondary"]
    labels, n_comp = component_labels(mdp)
    B = mdp.batch_size
    result = None
    if n_comp > B:
        flat = labels.reshape(-1)
        sizes = torch.bincount(flat[flat >= 0], minlength=n_comp)
        comp_map = torch.zeros(n_comp, dtype=torch.long, device=flat.device)
        cell_map = torch.arange(B, device=flat.device).repeat_interleave(mdp.n_states)
        comp_map[flat[flat >= 0]] = cell_map[flat >= 0]
        # the largest component of each map (ties: the first)
        best = torch.full((B,), -1, dtype=torch.long, device=flat.device)
        order = torch.argsort(sizes, stable=True)  # ascending: later writes win
        best[comp_map[order]] = order
        is_main = torch.zeros(n_comp, dtype=torch.bool, device=flat.device)
        is_main[best[best >= 0]] = True
        sec_cells = ((flat >= 0) & ~is_main[flat.clamp(min=0)]).nonzero().squeeze(1)
        if sec_cells.numel():
            comps = flat[sec_cells]
            uniq, local = torch.unique(comps, return_inverse=True)
            result = (sec_cells, local, int(uniq.numel()))
    cache["secondary"] = result
    return result


@dataclass
class ZState:
    """The stored partition-form recursion of one batch.

    zhat[t] (B, *state) is Z_t divided by every scale applied up to step t; ``norm[t]`` (B,) the
    per-map divisor m_t of step t; ``logscale[t]`` (B,) the log of the scales of V_t, so
    V_t = log zhat[t] + logscale[t] (+ ``comp_scale[t]`` on pocket cells). ``w_live`` = exp(r - max r)
    on live (non-terminal) states. Pockets (``secondary``: flat cells, pocket ids, count) are
    rescaled at ``comp_steps`` by ``comp_norm[t]`` (n_pockets,).
    """

    zhat: list[torch.Tensor]
    w_live: torch.Tensor
    norm: torch.Tensor
    logscale: torch.Tensor
    comp_norm: torch.Tensor | None
    comp_scale: torch.Tensor | None
    comp_steps: set[int]
    secondary: tuple[torch.Tensor, torch.Tensor, int] | None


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
        v = torch.log(z.zhat[t].masked_fill(~mask, 1.0)) + z.logscale[t].view(bshape)
        if z.secondary is not None:
            sec_cells, sec_id, _ = z.secondary
            v.view(-1)[sec_cells] += z.comp_scale[t][sec_id]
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


def plan(
    mdp: MDPLike, reward: torch.Tensor, horizon: int, compile: bool = False
) -> tuple[PartitionPlan | None, torch.Tensor]:
    """Finite-horizon soft VI in rescaled Z-space.

    Returns ``(plan, ok)``: ``ok`` (B,) bool marks the maps whose every stored Z stayed in the
    float range; ``plan`` is None when no map did. Values and visitations of maps with
    ``ok == False`` are not to be used (the caller replans them in log space).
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
    sec = None
    if grid:
        st = gk.stencil(mdp, dtype)
        value_step = gk.maybe_compiled(gk.z_value_step, compile)
        sec = secondary_cells(mdp)
    multi = sec is not None
    if multi:
        sec_cells, sec_id, n_comp = sec
        sec_map = sec_cells // mdp.n_states
    has_goals = bool(mdp.terminal.any())

    tiny = _TINY[dtype]
    zhat: list[torch.Tensor] = [None] * (horizon + 1)  # type: ignore[list-item]
    zhat[horizon] = mask.to(dtype)
    logscale = reward.new_zeros((horizon + 1, B))
    comp_scale = reward.new_zeros((horizon + 1, n_comp)) if multi else None
    norm = reward.new_ones((horizon + 1, B))  # the per-map divisor m_t applied at step t
    comp_norm = reward.new_ones((horizon + 1, n_comp)) if multi else None
    comp_steps: set[int] = set()  # steps at which the pockets were rescaled
    alive = torch.ones(B, dtype=torch.bool, device=mask.device)  # maps still in range so far
    smallest = []  # per step and map, the smallest Z on a passable cell (checked once at the end)
    w_goal = w.masked_fill(~mdp.terminal, 0.0) if has_goals else None
    for t in range(horizon - 1, -1, -1):
        goal_term = None
        if has_goals:
            # Terminal cells hold exp(r(g)); in this step's units exp(rmax + O_{t+1}(g)).
            off = logscale[t + 1].view(bshape).expand_as(w_goal)
            if multi:
                off = off.clone()
                off.view(-1)[sec_cells] += comp_scale[t + 1][sec_id]
            goal_term = w_goal * torch.exp(-off)
        if grid:
            y, m, low = value_step(zhat[t + 1], w_live, goal_term, mask, st.moves, st.corner, st.stay_weight)
        else:
            y = w_live * mdp.expect(zhat[t + 1]).sum(1)
            if goal_term is not None:
                y = y + goal_term
            m = y.reshape(B, -1).amax(1)
            m = torch.where(m > 0, m, torch.ones_like(m))
            y = y / m.view(bshape)
            low = y.masked_fill(~mask, 1.0).reshape(B, -1).amin(1)
        norm[t] = m
        logscale[t] = rmax + logscale[t + 1] + torch.log(m)
        if multi:
            comp_scale[t] = comp_scale[t + 1]
            if t % _COMPONENT_EVERY == 0 or t == 0:
                comp_steps.add(t)
                vals = y.reshape(-1)[sec_cells]
                mc = torch.zeros(n_comp, dtype=dtype, device=y.device).scatter_reduce(
                    0, sec_id, vals, "amax", include_self=False
                )
                mc = torch.where(mc > 0, mc, torch.ones_like(mc))
                y = y.clone()
                y.view(-1)[sec_cells] = vals / mc[sec_id]
                comp_norm[t] = mc
                comp_scale[t] = comp_scale[t] + torch.log(mc)
                low = y.masked_fill(~mask, 1.0).reshape(B, -1).amin(1)
        zhat[t] = y
        smallest.append(low)
        alive &= low >= tiny
        if t % 16 == 0 and not bool(alive.any()):
            return None, alive  # every map is out of range already: stop early

    # NaN compares False with everything, so test "all finite and >= tiny" positively, per map.
    ok = (torch.stack(smallest) >= tiny).all(0) & torch.isfinite(logscale).all(0)
    if multi:
        comp_ok = torch.isfinite(comp_scale).all(0)
        bad = torch.zeros(B, dtype=torch.bool, device=mask.device)
        bad[sec_map[~comp_ok[sec_id]]] = True
        ok = ok & ~bad
    if not bool(ok.any()):
        return None, ok

    z = ZState(zhat, w_live, norm, logscale, comp_norm, comp_scale, comp_steps, sec)
    return PartitionPlan(mdp, reward, horizon, z, compile=compile), ok


def _visitation(plan: PartitionPlan, starts: Starts, per_action: bool, compile: bool) -> torch.Tensor:
    """Expected visitations for a partition-form plan (same result as the log-space pass).

    On live cells Z_t = w * S_t / n_t (n_t the step's divisors), so d_t / S_t =
    d_t * w / (Z_t * n_t) needs no second stencil: one predecessor sum per step.
    """
    mdp, z = plan.mdp, plan.z
    zhat, w_live = z.zhat, z.w_live
    bshape = (mdp.batch_size, *([1] * len(mdp.state_shape)))
    grid = isinstance(mdp, GridMDP)
    dtype = zhat[0].dtype
    if grid:
        st = gk.stencil(mdp, dtype)
        visit_step = gk.maybe_compiled(gk.z_visit_step, compile)

    def step(t, d, need_next):
        scale = z.norm[t].view(bshape)
        if z.comp_norm is not None and t in z.comp_steps:
            sec_cells, sec_id, _ = z.secondary
            scale = scale.expand_as(zhat[t]).clone()
            scale.view(-1)[sec_cells] *= z.comp_norm[t][sec_id]
        if grid and not per_action:
            return visit_step(
                d, zhat[t], zhat[t + 1], w_live, scale, st.moves, st.corner_rev, st.stay_weight
            ), None
        u = d * w_live / torch.where(zhat[t] > 0, zhat[t] * scale, torch.ones_like(zhat[t]))
        nxt = mdp.expect(zhat[t + 1])  # (B, A, *state): Z_{t+1} of each action's target
        m = u.unsqueeze(1) * nxt if per_action else None
        d_next = None
        if need_next:
            if grid:
                d_next = zhat[t + 1] * gk.sum_stencil(u, st.moves, st.corner_rev, st.stay_weight, -1)
            else:
                d_next = zhat[t + 1] * mdp.push(u.unsqueeze(1).expand_as(nxt))
        return d_next, m

    return forward(mdp, starts, dtype, plan.horizon, step, per_action=per_action)
