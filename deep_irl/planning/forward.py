"""The one forward (visitation) loop; every visitation pass is this loop with its own step.

    d_0 = start_0,   d_{t+1} = step_t(d_t) + start_{t+1},   D = sum_{t<T} d_t,   D(s, a) = sum_t m_t(s, a)

``step(t, d, need_next) -> (d_next, m)``: d_next the mass one step later (None when not
needed), m the state-action mass d_t(s) pi_t(a|s) of live states (None unless asked for; a
finite-horizon step may also return None and hand over several steps' mass later, by the last
step at the latest). The loop keeps no reference to ``d`` after the next step, so a step may
write d_next into one of two buffers it alternates.
Finite horizon: start entries enter at their step. Discounted (``horizon`` None, t is None):
d_t carries gamma^t and the loop stops when the remaining mass is below ``tol``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from deep_irl.planning.bellman import MDPLike
from deep_irl.planning.starts import Starts, as_starts

StepFn = Callable[[int | None, torch.Tensor, bool], tuple[torch.Tensor | None, torch.Tensor | None]]


def forward(
    mdp: MDPLike,
    starts: Starts,
    dtype: torch.dtype,
    horizon: int | None,
    step: StepFn,
    *,
    per_action: bool = False,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> torch.Tensor:
    """Run the forward recursion; (B, *state) visitations, or (B, A, *state) with ``per_action``."""
    d = starts.to_dense(mdp, dtype, time=0)
    total = torch.zeros_like(d)
    total_sa = None
    if horizon is None:
        for _ in range(max_iter):
            total = total + d
            d, m = step(None, d, True)
            if per_action:
                total_sa = m if total_sa is None else total_sa + m
            if float(d.sum()) <= tol:
                break
        return total_sa if per_action else total
    # Start mass by step (sorted once): each step adds its entries in place, without a dense copy.
    order = torch.argsort(starts.time, stable=True)
    uniq, counts = torch.unique_consecutive(starts.time[order], return_counts=True)
    ends = torch.cumsum(counts, 0).tolist()
    entering = {int(t): order[a:b] for t, a, b in zip(uniq.tolist(), [0, *ends[:-1]], ends, strict=False)}
    for t in range(horizon):
        if t > 0 and t in entering:
            idx = entering[t]
            w = starts.weight[idx].to(dtype)
            if d.requires_grad or w.requires_grad:
                d = d + starts.to_dense(mdp, dtype, time=t)
            else:
                where = (starts.batch[idx], *torch.unravel_index(starts.state[idx], mdp.state_shape))
                d.index_put_(where, w, accumulate=True)
        total = total + d if d.requires_grad else total.add_(d)  # in place unless autograd tracks d
        last = t == horizon - 1
        if last and not per_action:
            break
        nxt, m = step(t, d, not last)
        if per_action and m is not None:  # a step may hand over the mass of several steps at once
            total_sa = m if total_sa is None else total_sa + m
        if not last:
            d = nxt
    return total_sa if per_action else total


def policy_step(
    mdp: MDPLike, policy: Callable[[int | None], torch.Tensor], dtype: torch.dtype, gamma: float
) -> StepFn:
    """The generic step for any MDP: m = d * live * pi_t, d' = gamma * push(m)."""
    live = (mdp.state_mask & ~mdp.terminal).to(dtype)

    def step(t, d, need_next):
        m = (d * live).unsqueeze(1) * policy(t)
        if not need_next:
            return None, m
        nxt = mdp.push(m)
        return (gamma * nxt if gamma != 1.0 else nxt), m

    return step


def policy_visitation(
    mdp: MDPLike,
    policy: Callable[[int | None], torch.Tensor],
    start: torch.Tensor | Starts,
    horizon: int | None,
    gamma: float = 1.0,
    *,
    per_action: bool = False,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Visitations of any policy: ``policy(t)`` gives pi_t(a|s) as (B, A, *state) (t is None
    for a stationary policy when ``horizon`` is None). Same conventions as
    :func:`~deep_irl.planning.expected_visitation` (terminal mass counted once, start entries at
    their step)."""
    starts = as_starts(start, mdp)
    starts.check(mdp, horizon)
    t0 = 0 if horizon is not None else None
    first = policy(t0)
    dtype = dtype or first.dtype
    # Reuse the first policy (callers pass closures that recompute it) and the stationary one.
    cached = policy if horizon is not None else (lambda t: first)

    def pol(t):
        return first if t == t0 else cached(t)

    step = policy_step(mdp, pol, dtype, gamma)
    return forward(mdp, starts, dtype, horizon, step, per_action=per_action, tol=tol, max_iter=max_iter)
