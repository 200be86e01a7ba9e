"""Apprenticeship learning by feature-expectation matching (Abbeel & Ng 2004), the projection method.

The lesson's section 4 baseline, with a linear reward r = w . phi over normalised features:

    mu(pi)  = mean over maps of sum_s D_pi(s) phi(s)   (D from the demonstrations' own starts and
                                                        horizons, as for MaxEnt)
    w_1     = mu_E - mu(pi_0)                            (pi_0: the policy of the zero reward)
    pi_i    = the planner's policy for r = w_i . phi     (soft: MaxEnt policy; hard: greedy)
    mu_bar_i = mu_bar_{i-1} + proj of (mu_i - mu_bar_{i-1}) onto (mu_E - mu_bar_{i-1})
    w_{i+1} = mu_E - mu_bar_i,  t_i = ||w_{i+1}||         stop when t_i <= tol

The returned reward is the w whose policy's feature expectations came closest to the expert's
(the smallest ||mu(pi_i) - mu_E||), scaled to ``reward_norm``.
"""

from __future__ import annotations

import torch

from deep_irl.data import Batch, Problem
from deep_irl.planning import (
    expected_visitation,
    policy_visitation,
    soft_value_iteration,
    value_iteration,
)
from deep_irl.rewards import LinearReward


def feature_expectations(batch: Batch, phi: torch.Tensor, visits: torch.Tensor) -> torch.Tensor:
    """mean over maps of sum_s D(s) phi(s): (C,)."""
    return (phi * visits.unsqueeze(1)).flatten(2).sum(-1).mean(0)


def _policy_visits(batch: Batch, reward: torch.Tensor, policy: str) -> torch.Tensor:
    if policy == "soft":
        plan = soft_value_iteration(batch.mdp, reward, **batch.planner_args())
        return expected_visitation(plan, batch.starts)
    if policy == "hard":
        hard = value_iteration(batch.mdp, reward, horizon=batch.horizon, gamma=batch.gamma)
        A = batch.mdp.n_actions
        return policy_visitation(
            batch.mdp,
            lambda t: hard.policy(A, t),
            batch.starts,
            batch.horizon,
            batch.gamma,
            dtype=reward.dtype,
        )
    raise ValueError(f"apprenticeship policy must be 'soft' or 'hard', got {policy!r}")


@torch.no_grad()
def apprenticeship_learning(
    model: LinearReward,
    problem: Problem,
    *,
    policy: str = "soft",
    iterations: int = 30,
    tol: float = 1e-4,
    reward_norm: float = 1.0,
    log=None,
) -> list[dict]:
    """Fit ``model``'s weights by the projection method on all maps of ``problem`` (planned with
    ``problem.planner``); returns the per-iteration history (margin t, feature-expectation gap).
    ``policy``: ``"soft"`` (the MaxEnt policy of each reward) or ``"hard"`` (its greedy policy)."""
    if not isinstance(model, LinearReward) or model.n_outputs != 1:
        raise ValueError("apprenticeship learning fits a LinearReward with a state reward (n_outputs=1)")
    batch = problem.batch()
    phi = model.normalize(batch.features) * batch.mdp.state_mask.unsqueeze(1)
    mu_e = feature_expectations(batch, phi, batch.expert)

    def reward_of(w: torch.Tensor) -> torch.Tensor:
        return torch.einsum("c,bc...->b...", w, phi)

    mu = feature_expectations(batch, phi, _policy_visits(batch, reward_of(torch.zeros_like(mu_e)), policy))
    mu_bar = mu
    w = mu_e - mu_bar
    best_w, best_gap = torch.zeros_like(w), float((mu - mu_e).norm())
    history = [{"iteration": 0, "margin": float(w.norm()), "policy_gap": best_gap}]
    for i in range(1, iterations + 1):
        t = float(w.norm())
        if t <= tol:
            break
        w_unit = w / t * reward_norm
        mu = feature_expectations(batch, phi, _policy_visits(batch, reward_of(w_unit), policy))
        step = mu - mu_bar
        denom = float(step @ step)
        if denom > 0:
            mu_bar = mu_bar + (step @ (mu_e - mu_bar)) / denom * step
        w = mu_e - mu_bar
        t_new = float(w.norm())
        gap = float((mu - mu_e).norm())
        history.append({"iteration": i, "margin": t_new, "policy_gap": gap})
        if log is not None:
            log({"apprenticeship/margin": t_new, "apprenticeship/policy_gap": gap}, i)
        if gap < best_gap:
            best_gap, best_w = gap, w_unit.clone()
    norm = float(best_w.norm())
    weight = best_w / norm * reward_norm if norm > 0 else best_w
    model.linear.weight.copy_(weight.view(1, -1).to(model.linear.weight.dtype))
    model.linear.bias.zero_()
    return history
