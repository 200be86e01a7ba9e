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


def secondary_cells(mdp: GridMDP) -> tuple[torch.Tensor, torch.Tensor, int] | None:
    """The cells outside each map's largest connected component (walled-off pockets): their flat
    indices into (B * H * W), their pocket id (0..n-1) and the number of pockets; None without any.

    Only these need their own rescaling: the per-map maximum already normalises the rest.
    """
    cache = mdp.__dict__.setdefault("_cache", {})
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


def plan(
    mdp: MDPLike, reward: torch.Tensor, horizon: int, compile: bool = False
) -> tuple[SoftPlan | None, torch.Tensor]:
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

    def step_values(t: int) -> torch.Tensor:
        v = torch.log(zhat[t].masked_fill(~mask, 1.0)) + logscale[t].view(bshape)
        if multi:
            v.view(-1)[sec_cells] += comp_scale[t][sec_id]
        return v.masked_fill(~mask, 0.0)

    out = SoftPlan(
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
            "comp_steps": comp_steps,
            "secondary": sec,
        },
    )
    return out, ok


def visitation(plan: SoftPlan, starts, per_action: bool = False) -> torch.Tensor:
    """Visitations of a partition-form plan; maps replanned in log space take those results."""
    out = _visitation(plan, starts, per_action)
    fallback = plan.extras.get("fallback")
    if fallback is not None:
        from deep_irl.planning.visitation import expected_visitation

        failed, sub = fallback
        sub_starts = select_starts(starts, failed, plan.mdp.batch_size)
        out[failed] = expected_visitation(sub.mdp, sub, sub_starts, per_action=per_action).to(out.dtype)
    return out


def select_starts(starts, index: torch.Tensor, n_maps: int):
    """The start entries on maps ``index`` (of ``n_maps``), re-numbered 0..len(index)-1."""
    from deep_irl.planning.visitation import Starts

    remap = torch.full((n_maps,), -1, dtype=torch.long, device=starts.batch.device)
    remap[index] = torch.arange(index.numel(), device=starts.batch.device)
    keep = remap[starts.batch] >= 0
    return Starts(remap[starts.batch[keep]], starts.state[keep], starts.weight[keep], starts.time[keep])


def _visitation(plan: SoftPlan, starts, per_action: bool = False) -> torch.Tensor:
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
        if ex["comp_norm"] is not None and t in ex["comp_steps"]:
            sec_cells, sec_id, _ = ex["secondary"]
            scale = scale.expand_as(zhat[t]).clone()
            scale.view(-1)[sec_cells] *= ex["comp_norm"][t][sec_id]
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
