"""The demonstrations' negative log-likelihood under a finite-horizon soft-optimal policy, with
its reward gradient from one forward visitation pass instead of an autograd graph.

With Q_t(s, a) = r(s, a) + gamma E[V_{t+1}(s') | s, a] and V_t = log sum_a exp Q_t, the
derivative of V_t(s) with respect to the reward is the visitation of the soft policy started at
(s, t) (discounted, terminal states counted once). Hence, for a demonstrated step (s, a) at step
t with weight w,

    d log pi_t(a|s) / dr = [local] + gamma [ D_{t+1}(P(. | s, a)) - D_{t+1}(sum_a' pi_t(a'|s) P(. | s, a')) ]

where D_{t+1}(mu) is the visitation from start mass mu entering at step t + 1, and the local
term, for a state-action reward only, is e_(s, a) - pi_t(. | s) e_s (a state reward cancels in
log pi). Summing over the demonstrated steps, by linearity

    d LL / dr = local + D(mu),   mu = sum_k w_k gamma [P(. | s_k, a_k) - sum_a pi_t(a|s_k) P(. | s_k, a)] at t_k + 1,

one forward pass of the plan from signed, time-indexed start mass (:class:`Starts`). A step
recorded without its action counts with the posterior of the actions that explain its next state
(as in :func:`~deep_irl.planning.demo_log_likelihood`, whose value this is). The values the
likelihood reads (V_t at the demonstrated states, V_{t+1} at their successors) are recorded by
the backward pass itself (``probes``), so a plan that keeps only checkpoints (``memory_gb``)
serves it as well: memory is that of the visitation objective, whatever the horizon. The
discounted (stationary) counterpart is :mod:`deep_irl.planning.stationary`.
"""

from __future__ import annotations

import torch

from deep_irl.planning.bellman import MDPLike, is_state_reward, normalize_reward
from deep_irl.planning.soft_vi import soft_value_iteration
from deep_irl.planning.starts import Probes, Starts
from deep_irl.planning.trajectories import Trajectories


class UnreachableDemonstrationError(ValueError):
    """A demonstrated state has probability 0 under the plan (V_t = -inf: with ``reach_goal``, no
    path from it reaches a goal in the steps left)."""


def finite_nll(
    mdp: MDPLike,
    reward: torch.Tensor,
    demos: Trajectories,
    weights: torch.Tensor,
    *,
    horizon: int,
    gamma: float = 1.0,
    reach_goal: bool = False,
    method: str = "auto",
    compile: bool = False,
    memory_gb: float | None = None,
    return_plan: bool = False,
):
    """- sum_n weights[n] log p(demo n) under the finite-horizon soft-optimal policy, differentiable
    in ``reward`` (B, *state) or (B, A, *state) through the visitation gradient of the module
    docstring (no autograd graph of the planner).

    ``weights`` (N,) are non-negative (e.g. ``demos.weights(B) / B``). The plan is made with the
    reward's dtype and the planner options (``method``, ``compile``, ``memory_gb``);
    ``return_plan`` also returns it.
    """
    weights = torch.as_tensor(weights, device=reward.device)
    if weights.shape != (demos.states.shape[0],) or bool((weights < 0).any()):
        raise ValueError(f"weights must be (N,) = ({demos.states.shape[0]},) and non-negative")
    reward = normalize_reward(mdp, reward)
    demos.check(mdp, horizon)
    options = {"method": method, "compile": compile, "memory_gb": memory_gb}
    out: dict = {}
    loss = _FiniteNLL.apply(
        reward, mdp, demos, weights, int(horizon), float(gamma), bool(reach_goal), options, out
    )
    return (loss, out["plan"]) if return_plan else loss


class _FiniteNLL(torch.autograd.Function):
    @staticmethod
    def forward(ctx, reward, mdp, demos, weights, horizon, gamma, reach_goal, options, out):  # noqa: D401
        with torch.no_grad():
            loss, grad, plan = _nll_and_gradient(
                mdp, reward.detach(), demos, weights, horizon, gamma, reach_goal, options
            )
        ctx.save_for_backward(grad)
        out["plan"] = plan
        return loss

    @staticmethod
    def backward(ctx, g):
        (grad,) = ctx.saved_tensors
        return g * grad, None, None, None, None, None, None, None, None


@torch.no_grad()
def finite_log_likelihood(
    mdp: MDPLike,
    reward: torch.Tensor,
    demos: Trajectories,
    *,
    horizon: int,
    gamma: float = 1.0,
    reach_goal: bool = False,
    **options,
) -> torch.Tensor:
    """log p(demonstration) per demonstration (N,), float64, as
    :func:`~deep_irl.planning.demo_log_likelihood` computes it, from the values the backward pass
    records (no slice kept beyond the budget, no forward pass, no gradient): held-out NLL on maps
    of any size. ``options``: the planner's (method, compile, memory_gb)."""
    reward = normalize_reward(mdp, reward)
    demos.check(mdp, horizon)
    steps = _step_log_likelihoods(mdp, reward, demos, int(horizon), float(gamma), bool(reach_goal), options)
    n_idx, step_ll = steps[0], steps[1]
    out = torch.zeros(demos.states.shape[0], dtype=torch.float64, device=reward.device)
    return out.index_add(0, n_idx, step_ll)


def _demo_steps(mdp: MDPLike, demos: Trajectories, horizon: int):
    """The demonstrated steps that carry likelihood (a next state or a recorded action)."""
    N, L = demos.states.shape
    k = torch.arange(L, device=demos.states.device)
    inside = k.unsqueeze(0) < demos.lengths.unsqueeze(1)
    has_next = (k.unsqueeze(0) + 1) < demos.lengths.unsqueeze(1)
    has_action = inside & (demos.actions >= 0) if demos.actions is not None else torch.zeros_like(inside)
    n_idx, k_idx = (has_next | has_action).nonzero(as_tuple=True)
    b = demos.batch[n_idx]
    s = demos.states[n_idx, k_idx]
    s_next = demos.states[n_idx, (k_idx + 1).clamp(max=L - 1)]
    term = mdp.terminal.reshape(mdp.batch_size, -1)[b, s]
    if bool(term.any()):
        i = int(n_idx[term.nonzero()[0]])
        raise ValueError(f"demonstration {i} continues after reaching a terminal state")
    t = demos.start_times(horizon)[n_idx] + k_idx
    action = None if demos.actions is None else demos.actions[n_idx, k_idx]
    return n_idx, b, s, s_next, t, has_next[n_idx, k_idx], has_action[n_idx, k_idx], action


def _step_log_likelihoods(mdp, reward, demos, T, gamma, reach_goal, options):
    """Each demonstrated step's log-likelihood from one probed backward pass: (demonstration of
    each step, step log-likelihood, and what the gradient needs: steps, plan, pi, took)."""
    B, A = mdp.batch_size, mdp.n_actions
    n_idx, b, s, s_next, t, hn, ha, action = _demo_steps(mdp, demos, T)
    K = b.numel()
    nxt, prob = mdp.successors_at(b, s)  # (K, A, J)
    J = nxt.shape[-1]
    # V_t(s_k) and V_{t+1}(every successor of s_k): recorded by the backward pass.
    probes = Probes(
        torch.cat([b, b.view(-1, 1, 1).expand(K, A, J).reshape(-1)]),
        torch.cat([s, nxt.reshape(-1)]),
        torch.cat([t, (t + 1).view(-1, 1, 1).expand(K, A, J).reshape(-1)]),
    )
    plan = soft_value_iteration(
        mdp, reward, horizon=T, gamma=gamma, reach_goal=reach_goal, probes=probes, **options
    )
    v_now, v_next = plan.probed[:K], plan.probed[K:].view(K, A, J)
    if not bool(torch.isfinite(v_now).all()):
        i = int((~torch.isfinite(v_now)).nonzero()[0])
        raise UnreachableDemonstrationError(
            f"demonstration {int(n_idx[i])} is at state {int(s[i])} of map {int(b[i])} at step {int(t[i])}, "
            "from where no planned path goes on (its value is -inf: with reach_goal, no goal can be "
            "reached in the steps left); its likelihood is 0. Check the map's goal and passable cells, "
            "or give the demonstration a longer horizon"
        )
    prob64 = prob.to(torch.float64)
    # successors' values: 0 probability entries (unavailable actions) must not bring -inf in
    ev = (prob64 * torch.where(prob64 > 0, v_next, torch.zeros_like(v_next))).sum(-1)  # (K, A)
    state_reward = is_state_reward(mdp, reward)
    r = (reward.reshape(B, -1)[b, s].unsqueeze(1) if state_reward else reward.reshape(B, A, -1)[b, :, s]).to(
        torch.float64
    )
    choice = mdp.choice_mask.reshape(B, A, -1)[b, :, s]
    q = (r + gamma * ev).masked_fill(~choice, float("-inf"))
    log_pi = q - v_now.unsqueeze(1)
    pi = torch.exp(log_pi)
    p_next = (prob64 * (nxt == s_next.view(-1, 1, 1)).to(torch.float64)).sum(-1)  # (K, A)
    p_next = torch.where(hn.unsqueeze(1), p_next, torch.ones_like(p_next))  # no next state: log 1
    # The step's log-likelihood, and which action it took (one-hot, or the posterior).
    post = pi * p_next
    marg = post.sum(1)
    post = post / marg.clamp(min=1e-300).unsqueeze(1)
    if action is not None:
        a = action.clamp(min=0)
        onehot = torch.nn.functional.one_hot(a, A).to(torch.float64)
        lp_a = log_pi.gather(1, a.view(-1, 1)).squeeze(1)
        lp_p = torch.log(p_next.gather(1, a.view(-1, 1)).squeeze(1))
        with_action = lp_a + torch.where(hn, lp_p, torch.zeros_like(lp_p))
        step_ll = torch.where(ha, with_action, torch.where(hn, torch.log(marg), torch.zeros_like(marg)))
        took = torch.where(ha.unsqueeze(1), onehot, post)
    else:
        step_ll = torch.log(marg)
        took = post
    return n_idx, step_ll, (b, s, t, nxt, prob64, pi, took, plan)


def _nll_and_gradient(mdp, reward, demos, weights, T, gamma, reach_goal, options):
    """(loss, d loss / d reward, plan) of the module docstring, without autograd."""
    B, A = mdp.batch_size, mdp.n_actions
    dtype = reward.dtype
    n_idx, step_ll, (b, s, t, nxt, prob64, pi, took, plan) = _step_log_likelihoods(
        mdp, reward, demos, T, gamma, reach_goal, options
    )
    K, _, J = nxt.shape
    w = weights.to(torch.float64)[n_idx]
    # A step with neither a recorded action nor a next state carries nothing (not in the list).
    loss = -(w * step_ll).sum()
    state_reward = is_state_reward(mdp, reward)
    # Gradient: signed mass gamma w (took - pi) P(. | s, a) entering at t + 1 (steps before T - 1).
    later = t + 1 < T
    mass = (gamma * w.unsqueeze(1) * (took - pi)).unsqueeze(-1) * prob64  # (K, A, J)
    keep = later.view(-1, 1, 1).expand(K, A, J) & (mass != 0)
    starts = Starts(
        b.view(-1, 1, 1).expand(K, A, J)[keep],
        nxt[keep],
        mass[keep].to(dtype),
        (t + 1).view(-1, 1, 1).expand(K, A, J)[keep],
    )
    grad = plan.visitation(starts, per_action=not state_reward)
    if not state_reward:
        local = (w.unsqueeze(1) * (took - pi)).to(grad.dtype)  # (K, A)
        flat = grad.reshape(B, A, -1)
        flat.index_put_(
            (
                b.view(-1, 1).expand(-1, A),
                torch.arange(A, device=b.device).expand(K, A),
                s.view(-1, 1).expand(-1, A),
            ),
            local,
            accumulate=True,
        )
    return loss.to(dtype), (-grad).to(dtype), plan
