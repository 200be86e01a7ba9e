"""The rescaled partition-function form of finite-horizon soft value iteration (Ziebart's Z-space).

For deterministic dynamics, gamma = 1 and a state reward, Z_t = exp(V_t) obeys a *linear*
recursion with no exp or log per step:

    Z_t(s) = exp(r(s)) * S_t(s),   S_t(s) = sum_{a available} Z_{t+1}(next_a(s)),   Z_t(g) = exp(r(g))
    pi_t(a|s) = Z_{t+1}(next_a(s)) / S_t(s)
    d_{t+1}(s') = Z_{t+1}(s') * sum_{(s, a) -> s'} d_t(s) / S_t(s)

Rescaling keeps numbers in range: every step divides Z_t by its per-map maximum, and on maps with
several connected components every few steps also by each component's maximum (a walled-off
pocket has fewer paths, so its Z falls behind the rest of the map by a factor that grows with T;
components never exchange mass, so they can be scaled independently). The logs of the scales are
kept, so values are exact.

What rescaling cannot fix is range *within* a component: a cell whose value is more than ~70
(float32) below its component's best underflows, and the policy there becomes 0/0. :func:`plan`
checks every stored Z of every passable cell against a safe normal threshold and returns None when
any falls below, so the caller falls back to log space (always right).
"""

from __future__ import annotations

import numpy as np
import torch

from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.soft_vi import MDPLike, SoftPlan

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
    cache = mdp.__dict__.setdefault("_cache", {})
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


def plan(mdp: MDPLike, reward: torch.Tensor, horizon: int, compile: bool = False) -> SoftPlan | None:
    """Finite-horizon soft VI in rescaled Z-space, or None when the float range is exceeded."""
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
        st = gk.stencil(mdp, dtype)
        value_step = gk.maybe_compiled(gk.z_value_step, compile)
        labels, n_comp = component_labels(mdp)
        multi = n_comp > B
    else:
        multi = False
    flat_labels = labels.reshape(-1) if multi else None
    safe_labels = labels.clamp(min=0) if multi else None
    keep = flat_labels >= 0 if multi else None
    has_goals = bool(mdp.terminal.any())

    tiny = _TINY[dtype]
    zhat: list[torch.Tensor] = [None] * (horizon + 1)  # type: ignore[list-item]
    zhat[horizon] = mask.to(dtype)
    logscale = reward.new_zeros((horizon + 1, B))
    comp_scale = reward.new_zeros((horizon + 1, n_comp)) if multi else None
    norm = reward.new_ones((horizon + 1, B))  # the per-map divisor m_t applied at step t
    comp_norm = reward.new_ones((horizon + 1, n_comp)) if multi else None
    smallest = []  # per step, the smallest Z on a passable cell (checked once at the end)
    w_goal = w.masked_fill(~mdp.terminal, 0.0) if has_goals else None
    for t in range(horizon - 1, -1, -1):
        goal_term = None
        if has_goals:
            # Terminal cells hold exp(r(g)); in this step's units exp(rmax + O_{t+1}(g)).
            off = logscale[t + 1].view(bshape)
            if multi:
                off = off + comp_scale[t + 1][safe_labels]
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
            low = y.masked_fill(~mask, 1.0).amin()
        norm[t] = m
        logscale[t] = rmax + logscale[t + 1] + torch.log(m)
        if multi:
            comp_scale[t] = comp_scale[t + 1]
            if t % _COMPONENT_EVERY == 0 or t == 0:
                mc = torch.zeros(n_comp, dtype=dtype, device=y.device).scatter_reduce(
                    0, flat_labels[keep], y.reshape(-1)[keep], "amax", include_self=False
                )
                mc = torch.where(mc > 0, mc, torch.ones_like(mc))
                y = y / mc[safe_labels]
                comp_norm[t] = mc
                comp_scale[t] = comp_scale[t] + torch.log(mc)
                low = y.masked_fill(~mask, 1.0).amin()
        zhat[t] = y
        smallest.append(low)

    # NaN compares False with everything, so test "all finite and >= tiny" positively.
    ok = bool((torch.stack(smallest) >= tiny).all()) and bool(torch.isfinite(logscale).all())
    if multi:
        ok = ok and bool(torch.isfinite(comp_scale).all())
    if not ok:
        return None

    def step_values(t: int) -> torch.Tensor:
        v = torch.log(zhat[t].masked_fill(~mask, 1.0)) + logscale[t].view(bshape)
        if multi:
            v = v + comp_scale[t][safe_labels]
        return v.masked_fill(~mask, 0.0)

    return SoftPlan(
        mdp,
        reward,
        horizon,
        1.0,
        None,
        iterations=horizon,
        method="partition",
        step_values=step_values,
        extras={
            "zhat": zhat,
            "compile": compile,
            "w_live": w_live,
            "norm": norm,
            "comp_norm": comp_norm,
            "labels": safe_labels,
        },
    )


def visitation(plan: SoftPlan, starts, per_action: bool = False) -> torch.Tensor:
    """Expected visitations for a partition-form plan (same result as the log-space pass).

    On live cells Z_t = w * S_t / n_t (n_t the step's divisors), so d_t / S_t =
    d_t * w / (Z_t * n_t) needs no second stencil: one predecessor sum per step.
    """
    mdp = plan.mdp
    ex = plan.extras
    zhat, w_live, norm = ex["zhat"], ex["w_live"], ex["norm"]
    B = mdp.batch_size
    bshape = (B, *([1] * len(mdp.state_shape)))
    T = plan.horizon
    grid = isinstance(mdp, GridMDP)
    if grid:
        st = gk.stencil(mdp, zhat[0].dtype)
        visit_step = gk.maybe_compiled(gk.z_visit_step, ex.get("compile", False))
    times = set(torch.unique(starts.time).tolist())
    d = starts.to_dense(mdp, zhat[0].dtype, time=0)
    total = torch.zeros_like(d)
    total_sa = None
    for t in range(T):
        if t > 0 and t in times:
            d = d + starts.to_dense(mdp, zhat[0].dtype, time=t)
        total = total + d
        if t == T - 1 and not per_action:
            break
        scale = norm[t].view(bshape)
        if ex["comp_norm"] is not None:
            scale = scale * ex["comp_norm"][t][ex["labels"]]
        if grid and not per_action:
            d = visit_step(d, zhat[t], zhat[t + 1], w_live, scale, st.moves, st.corner_rev, st.stay_weight)
            continue
        u = d * w_live / torch.where(zhat[t] > 0, zhat[t] * scale, torch.ones_like(zhat[t]))
        nxt = mdp.expect(zhat[t + 1])  # (B, A, *state): Z_{t+1} of each action's target
        if per_action:
            m = u.unsqueeze(1) * nxt
            total_sa = m if total_sa is None else total_sa + m
        if t < T - 1:
            if grid:
                d = zhat[t + 1] * gk.sum_stencil(u, st.moves, st.corner_rev, st.stay_weight, -1)
            else:
                d = zhat[t + 1] * mdp.push(u.unsqueeze(1).expand_as(nxt))
    return total_sa if per_action else total
