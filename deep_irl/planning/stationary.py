"""The demonstrations' negative log-likelihood under the discounted (stationary) soft-optimal
policy, with its reward gradient by the implicit function theorem instead of autograd.

Discounted soft value iteration converges to V = logsumexp_a Q, Q(s, a) = r(s) + gamma P_sa V.
Differentiating the fixed point, dV(s)/dr = D_s, the discounted visitations of the soft policy
from s (D_s = e_s + gamma sum_a pi(a|s) P_sa D). Hence, for a state reward,

    d log pi(a|s) / dr = gamma [ P_sa D  -  sum_a' pi(a'|s) P_sa' D ],

and the log-likelihood of demonstrated steps (s_k, a_k) has the gradient

    d LL / dr = gamma [ D(mu_demo) - D(mu_pi) ],
    mu_demo = sum_k w_k P(. | s_k, a_k),   mu_pi = sum_k w_k sum_a pi(a|s_k) P(. | s_k, a),

two forward visitation passes from non-negative start masses (w_k: each demonstration's weight).
A step recorded without its action counts with the posterior of the actions that explain its
next state. A state-action reward adds the local term w_k (e_(s_k, a_k) - pi(.|s_k) e_s_k) and
uses state-action visitations. Autograd through the fixed-point loop stores every iteration
(hundreds at gamma = 0.9; it once filled 24 GB); this costs two visitation passes and no graph.

The plan is made in float64 (cheap next to the network) so that the fixed point and the gradient
are accurate to ~1e-10 whatever the network's dtype; the gradient is returned in its dtype.
"""

from __future__ import annotations

import torch

from deep_irl.planning.bellman import MDPLike, normalize_reward
from deep_irl.planning.forward import policy_visitation
from deep_irl.planning.objectives import demo_log_likelihood
from deep_irl.planning.soft_vi import soft_value_iteration
from deep_irl.planning.starts import Starts
from deep_irl.planning.trajectories import Trajectories


def stationary_nll(
    mdp: MDPLike,
    reward: torch.Tensor,
    demos: Trajectories,
    weights: torch.Tensor,
    *,
    gamma: float,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    return_plan: bool = False,
):
    """- sum_n weights[n] log p(demo n) under the discounted soft-optimal policy, differentiable in
    ``reward`` (B, *state) or (B, A, *state) through the implicit gradient (module docstring).

    ``weights`` (N,) are non-negative (e.g. ``demos.weights(B) / B``: the mean over each map's
    demonstrations, then over maps). ``return_plan`` also returns the float64 plan.
    """
    if not 0.0 <= float(gamma) < 1.0:
        raise ValueError(f"stationary_nll needs a discount gamma in [0, 1), got {gamma}")
    if bool(mdp.terminal.any()):
        raise ValueError(
            "stationary_nll: MDPs with terminal states are not covered by the implicit gradient; "
            "use demo_log_likelihood (autograd) or a finite horizon"
        )
    weights = torch.as_tensor(weights, device=reward.device)
    if weights.shape != (demos.states.shape[0],) or bool((weights < 0).any()):
        raise ValueError(f"weights must be (N,) = ({demos.states.shape[0]},) and non-negative")
    reward = normalize_reward(mdp, reward)
    demos.check(mdp, None)
    out: dict = {}
    loss = _StationaryNLL.apply(reward, mdp, demos, weights, float(gamma), tol, max_iter, out)
    return (loss, out["plan"]) if return_plan else loss


class _StationaryNLL(torch.autograd.Function):
    @staticmethod
    def forward(ctx, reward, mdp, demos, weights, gamma, tol, max_iter, out):  # noqa: D401
        with torch.no_grad():
            r64 = reward.detach().double()
            plan = soft_value_iteration(mdp, r64, gamma=gamma, method="log", tol=tol, max_iter=max_iter)
            ll = demo_log_likelihood(mdp, r64, demos, gamma=gamma, plan=plan)
            loss = -(ll * weights.double()).sum()
            grad = _likelihood_gradient(mdp, plan, demos, weights.double(), gamma, tol, max_iter)
        ctx.save_for_backward(grad.to(reward.dtype))
        out["plan"] = plan
        return loss.to(reward.dtype)

    @staticmethod
    def backward(ctx, g):
        (grad,) = ctx.saved_tensors
        return -g * grad, None, None, None, None, None, None, None


def _likelihood_gradient(mdp, plan, demos: Trajectories, weights, gamma, tol, max_iter) -> torch.Tensor:
    """d/dr of sum_n weights[n] log p(demo n), in the reward's shape (module docstring)."""
    B, A = mdp.batch_size, mdp.n_actions
    N, L = demos.states.shape
    k = torch.arange(L, device=demos.states.device)
    inside = k.unsqueeze(0) < demos.lengths.unsqueeze(1)
    has_next = (k.unsqueeze(0) + 1) < demos.lengths.unsqueeze(1)
    if demos.actions is not None:
        has_action = inside & (demos.actions >= 0)
    else:
        has_action = torch.zeros_like(inside)
    n_idx, k_idx = (has_next | has_action).nonzero(as_tuple=True)
    b = demos.batch[n_idx]
    s = demos.states[n_idx, k_idx]
    s_next = demos.states[n_idx, (k_idx + 1).clamp(max=L - 1)]
    w = weights[n_idx]

    pi = plan.policy().reshape(B, A, -1)[b, :, s]  # (K, A)
    nxt, prob = mdp.successors_at(b, s)  # (K, A, J)
    prob = prob.to(pi.dtype)
    # Which action each step took: one-hot where recorded, else the posterior given s_next.
    p_next = (prob * (nxt == s_next.view(-1, 1, 1)).to(prob.dtype)).sum(-1)  # (K, A)
    post = pi * p_next
    post = post / post.sum(1, keepdim=True).clamp(min=1e-300)
    if demos.actions is not None:
        a = demos.actions[n_idx, k_idx]
        onehot = torch.nn.functional.one_hot(a.clamp(min=0), A).to(pi.dtype)
        took = torch.where(has_action[n_idx, k_idx].unsqueeze(1), onehot, post)
    else:
        took = post

    # Both passes run as one over the maps stacked twice (rows B.. carry mu_pi): one loop of
    # small ops instead of two, and the same policy on both copies.
    K, _, J = nxt.shape
    mass = torch.cat([took, pi]).mul(w.repeat(2).unsqueeze(1)).unsqueeze(-1) * prob.repeat(2, 1, 1)
    starts = Starts(
        torch.cat([b, b + B]).view(-1, 1, 1).expand(2 * K, A, J).reshape(-1),
        nxt.repeat(2, 1, 1).reshape(-1),
        mass.reshape(-1),
        torch.zeros(2 * K * A * J, dtype=torch.long, device=b.device),
    )
    twice = mdp.select(torch.arange(B, device=b.device).repeat(2))
    pi_all = plan.policy()
    pi_twice = torch.cat([pi_all, pi_all])
    per_action = plan.state_action_reward
    both = policy_visitation(
        twice, lambda t: pi_twice, starts, None, gamma, per_action=per_action, tol=tol, max_iter=max_iter
    )
    d_demo, d_pi = both[:B], both[B:]
    grad = gamma * (d_demo - d_pi)
    if per_action:
        local = (w.unsqueeze(1) * (took - pi)).to(grad.dtype)  # (K, A)
        flat = grad.reshape(B, A, -1)
        flat.index_put_(
            (
                b.view(-1, 1).expand(-1, A),
                torch.arange(A, device=b.device).expand(len(b), A),
                s.view(-1, 1).expand(-1, A),
            ),
            local,
            accumulate=True,
        )
    return grad
