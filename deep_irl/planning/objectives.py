"""MaxEnt IRL objectives: the visitation-matching loss and the exact demonstration log-likelihood.

``maxent_loss`` = sum_b [log Z_b(r) - <D_E_b, r_b>]. Its gradient with respect to the reward is
exactly D - D_E (expected minus expert visitations): the backward pass is the planner's own
forward visitation pass, so no autograd graph of the value iteration is kept. For deterministic
dynamics and demonstrations started at their own start states with their own horizons, the loss
value is the demonstrations' negative log-likelihood (up to a reward-independent constant).

``demo_log_likelihood`` is the exact log-probability of each demonstration under the soft-optimal
policy and the dynamics, by autograd through log-space soft value iteration (memory grows with
T * A * S: meant for checks and small problems).
"""

from __future__ import annotations

import torch

from deep_irl.planning.bellman import MDPLike, normalize_reward
from deep_irl.planning.checks import check_goals_reachable
from deep_irl.planning.soft_vi import soft_value_iteration
from deep_irl.planning.starts import Probes, Starts, as_starts
from deep_irl.planning.trajectories import Trajectories
from deep_irl.planning.visitation import expected_visitation, log_partition


class _LogPartition(torch.autograd.Function):
    """log Z(r) per map with d log Z / d r = expected visitations (computed in forward)."""

    @staticmethod
    def forward(ctx, reward, mdp, starts, horizon, gamma, plan_kwargs, out):  # noqa: D401
        sa = reward.ndim == len(mdp.state_shape) + 2
        with torch.no_grad():
            # Finite horizon: the backward pass records V_t at the start entries itself (a plan
            # that keeps only checkpoints then needs no recomputation for log Z).
            probes = None if horizon is None else Probes(starts.batch, starts.state, starts.time)
            plan = soft_value_iteration(
                mdp, reward.detach(), horizon=horizon, gamma=gamma, probes=probes, **plan_kwargs
            )
            logz = log_partition(plan, starts)
            if bool(torch.isneginf(logz).any()):  # reach_goal from a start that reaches no goal
                check_goals_reachable(plan, starts.batch, starts.state, starts.time, "start entry")
            visits = expected_visitation(plan, starts, per_action=sa)
        ctx.save_for_backward(visits)
        out["plan"], out["visitation"] = plan, visits
        return logz

    @staticmethod
    def backward(ctx, grad):
        (visits,) = ctx.saved_tensors
        g = grad.view(-1, *([1] * (visits.ndim - 1))) * visits
        return g, None, None, None, None, None, None


def maxent_loss(
    mdp: MDPLike,
    reward: torch.Tensor,
    expert_visitation: torch.Tensor,
    start: torch.Tensor | Starts,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    reduction: str = "sum",
    return_details: bool = False,
    **plan_kwargs,
):
    """The MaxEnt IRL loss whose reward gradient is exactly (expected - expert) visitations.

    Args:
        mdp, reward: as for :func:`soft_value_iteration`; the reward may carry a graph (a network).
        expert_visitation: (B, *state) for a state reward, (B, A, *state) for a state-action one;
            with the same normalisation as ``start`` (see :meth:`Trajectories.visitation`).
        start: dense (B, *state) or :class:`Starts` (e.g. :meth:`Trajectories.starts`).
        reduction: ``"sum"`` over maps (gradient exactly D - D_E), ``"mean"`` or ``"none"`` (B,).
        return_details: also return a dict with the ``plan`` and the expected ``visitation``.
        plan_kwargs: ``method``, ``compile``, ``tol``, ``max_iter`` for the planner.
    """
    reward = normalize_reward(mdp, reward)
    if expert_visitation.shape != reward.shape:
        raise ValueError(
            f"expert_visitation shape {tuple(expert_visitation.shape)} must match the reward's "
            f"{tuple(reward.shape)}"
        )
    starts = as_starts(start, mdp)
    details: dict = {}
    logz = _LogPartition.apply(reward, mdp, starts, horizon, gamma, plan_kwargs, details)
    expert = expert_visitation.to(reward.dtype)
    per_map = logz - (expert * reward).flatten(1).sum(1)
    if reduction == "sum":
        loss = per_map.sum()
    elif reduction == "mean":
        loss = per_map.mean()
    elif reduction == "none":
        loss = per_map
    else:
        raise ValueError(f"reduction must be 'sum', 'mean' or 'none', got {reduction!r}")
    return (loss, details) if return_details else loss


def demo_log_likelihood(
    mdp: MDPLike,
    reward: torch.Tensor,
    demos: Trajectories,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    plan=None,
    **plan_kwargs,
) -> torch.Tensor:
    """log p(demonstration) per demonstration, (N,), differentiable in ``reward`` by autograd.

    State-only demonstrations: sum_k log sum_a pi_t(a|s_k) P(s_{k+1}|s_k, a).
    With actions: sum_k [log pi_t(a_k|s_k) + log P(s_{k+1}|s_k, a_k)], including the final
    recorded action's log pi. Step k of a demonstration of L states is planned at step
    t = T - L + k (finite horizon) or with the stationary policy (discounted). Pass ``plan`` to
    reuse a plan (its values must carry the graph you want to differentiate).
    """
    reward = normalize_reward(mdp, reward)
    demos.check(mdp, horizon)
    if plan is None:
        plan = soft_value_iteration(mdp, reward, horizon=horizon, gamma=gamma, method="log", **plan_kwargs)
    B, _S, A = mdp.batch_size, mdp.n_states, mdp.n_actions
    N, L = demos.states.shape
    k = torch.arange(L, device=demos.states.device)
    inside = k.unsqueeze(0) < demos.lengths.unsqueeze(1)
    has_next = (k.unsqueeze(0) + 1) < demos.lengths.unsqueeze(1)
    has_action = inside & (demos.actions >= 0) if demos.actions is not None else torch.zeros_like(inside)
    use = has_next | has_action
    n_idx, k_idx = use.nonzero(as_tuple=True)
    b = demos.batch[n_idx]
    s = demos.states[n_idx, k_idx]
    s_next = demos.states[n_idx, (k_idx + 1).clamp(max=L - 1)]
    term = mdp.terminal.reshape(B, -1)[b, s]
    if bool(term.any()):
        i = int(n_idx[term.nonzero()[0]])
        raise ValueError(f"demonstration {i} continues after reaching a terminal state")

    values = plan.values
    if plan.horizon is not None:  # reach_goal: a demonstration from a start that reaches no goal
        check_goals_reachable(
            plan, demos.batch, demos.states[:, 0], demos.start_times(plan.horizon), "demonstration"
        )
    if plan.horizon is None:
        v_now = values.reshape(B, -1)[b, s]
        v_next_table = values.reshape(B, -1)
        v_next_rows = b
    else:
        t = demos.start_times(plan.horizon)[n_idx] + k_idx
        vt = values.reshape(plan.horizon + 1, B, -1)
        v_now = vt[t, b, s]
        v_next_table = vt.reshape((plan.horizon + 1) * B, -1)
        v_next_rows = (t + 1) * B + b
    nxt, prob = mdp.successors_at(b, s)  # (K, A, J)
    prob = prob.to(values.dtype)
    ev = (prob * v_next_table[v_next_rows.view(-1, 1, 1), nxt]).sum(-1)  # (K, A)
    r = (
        plan.reward.reshape(B, -1)[b, s].unsqueeze(1)
        if not plan.state_action_reward
        else (plan.reward.reshape(B, A, -1)[b, :, s])
    )
    choice = mdp.choice_mask.reshape(B, A, -1)[b, :, s]
    q = (r + plan.gamma * ev).masked_fill(~choice, float("-inf"))
    log_pi = q - v_now.unsqueeze(1)
    p_next = (prob * (nxt == s_next.view(-1, 1, 1)).to(prob.dtype)).sum(-1)  # (K, A)
    hn = has_next[n_idx, k_idx]
    ha = has_action[n_idx, k_idx]
    # A step without a next state (a final recorded action) has p_next = 0: take its log of 1, so
    # that the unused branch of the torch.where below is finite (else its gradient is 0 * inf = NaN).
    p_next = torch.where(hn.unsqueeze(1), p_next, torch.ones_like(p_next))
    if demos.actions is not None:
        a = demos.actions[n_idx, k_idx].clamp(min=0)
        lp_a = log_pi.gather(1, a.view(-1, 1)).squeeze(1)
        lp_p = torch.log(p_next.gather(1, a.view(-1, 1)).squeeze(1))
        step_ll = torch.where(ha, lp_a, torch.zeros_like(lp_a)) + torch.where(
            hn, lp_p, torch.zeros_like(lp_p)
        )
        # State-only steps inside an action-annotated set (action missing): marginalise. Rows
        # that do not marginalise (e.g. an action at a demonstration's last state, where every
        # p_next is 0) get a dummy 0 *before* the logsumexp: an all -inf row would give a NaN
        # gradient that the outer where cannot mask (0 * NaN = NaN).
        need = (hn & ~ha).unsqueeze(1)
        x = torch.where(need, log_pi + torch.log(p_next), torch.zeros_like(log_pi))
        marg = torch.logsumexp(x, 1)
        step_ll = torch.where(ha, step_ll, torch.where(hn, marg, torch.zeros_like(marg)))
    else:
        step_ll = torch.logsumexp(log_pi + torch.log(p_next), 1)
    out = torch.zeros(N, dtype=values.dtype, device=values.device)
    return out.index_add(0, n_idx, step_ll)
