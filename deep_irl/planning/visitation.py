"""Expected state (and state-action) visitations of the soft-optimal policy, and log Z.

    d_0 = start,   d_{t+1}(s') = gamma * sum_{s non-terminal, a} d_t(s) pi_t(a|s) P(s'|s, a)
    D = sum_{t<T} d_t   (finite horizon)      D = sum_t d_t   (discounted, d_t carries gamma^t)

Mass that reaches a terminal state is counted there once and leaves. Start mass may enter at a
later step (:class:`~deep_irl.planning.starts.Starts` ``time``). The policy is recomputed per step
from the stored values, so memory stays O(T * B * S). Each plan type runs its own step through
the one forward loop (:mod:`deep_irl.planning.forward`).
"""

from __future__ import annotations

import warnings

import torch

from deep_irl.planning.forward import policy_visitation  # noqa: F401  (re-exported)
from deep_irl.planning.plan import SoftPlan
from deep_irl.planning.starts import Starts, as_starts  # noqa: F401  (re-exported)


def log_partition(plan: SoftPlan, start: torch.Tensor | Starts) -> torch.Tensor:
    """log Z per map, (B,): sum over start entries of weight * V_{time}(state)."""
    starts = as_starts(start, plan.mdp)
    B = plan.mdp.batch_size
    out = torch.zeros(B, dtype=plan.reward.dtype, device=plan.reward.device)
    p = plan.probes
    if p is not None and p.batch is starts.batch and p.state is starts.state and p.time is starts.time:
        # the backward pass recorded V_t at exactly these entries (no slice is read again)
        return out.index_add(0, starts.batch, (starts.weight.double() * plan.probed).to(out.dtype))
    if plan.horizon is None:
        v = plan.values.flatten(1)[starts.batch, starts.state]
        return out.index_add(0, starts.batch, starts.weight.to(v.dtype) * v)
    for t in torch.unique(starts.time).tolist():
        keep = starts.time == t
        v = plan.state_values(t).reshape(B, -1)[starts.batch[keep], starts.state[keep]]
        out = out.index_add(0, starts.batch[keep], starts.weight[keep].to(v.dtype) * v)
    return out


def expected_visitation(
    plan: SoftPlan,
    start: torch.Tensor | Starts,
    *legacy,
    per_action: bool = False,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    compile: bool = False,
) -> torch.Tensor:
    """Expected visitations D of the plan's policy from ``start`` (dense (B, *state) or
    :class:`Starts`).

    Returns (B, *state), or (B, A, *state) state-action visitations with ``per_action``
    (D(s, a) = sum_t d_t(s) pi_t(a|s); terminal states take no action, so their rows are 0).
    Discounted: iterates until the remaining mass is below ``tol`` (or ``max_iter``).
    ``compile`` runs the fused grid step through torch.compile (plans remember their own).

    The old form ``expected_visitation(mdp, plan, start)`` still works, with a
    DeprecationWarning (the MDP is the plan's own: ``plan.mdp``).
    """
    if not isinstance(plan, SoftPlan):
        if not isinstance(start, SoftPlan) or len(legacy) != 1:
            raise TypeError("expected_visitation(plan, start): the first argument must be a SoftPlan")
        warnings.warn(
            "expected_visitation(mdp, plan, start) is deprecated; call expected_visitation(plan, start)",
            DeprecationWarning,
            stacklevel=2,
        )
        mdp, plan, start = plan, start, legacy[0]
        if plan.mdp is not mdp:
            raise ValueError("expected_visitation: the plan was made for another MDP object")
    elif legacy:
        raise TypeError(
            f"expected_visitation(plan, start) takes 2 positional arguments, got {2 + len(legacy)}"
        )
    starts = as_starts(start, plan.mdp)
    starts.check(plan.mdp, plan.horizon)
    return plan.visitation(starts, per_action=per_action, tol=tol, max_iter=max_iter, compile=compile)
