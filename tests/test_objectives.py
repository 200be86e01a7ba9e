"""The MaxEnt loss and the demonstration log-likelihood: exact gradients, against autograd, finite
differences and a brute-force trajectory probability."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import (
    Trajectories,
    demo_log_likelihood,
    expected_visitation,
    maxent_loss,
    soft_value_iteration,
)
from deep_irl.testing import dense_grid, dense_soft_vi, random_grid, random_lattice


def _random_walks(rng, mdp, n, length, horizon_tail=False):
    """Random valid state sequences (and their actions) on map 0 of a GridMDP / TabularMDP."""
    states, actions = [], []
    valid_cells = np.flatnonzero(mdp.state_mask[0].reshape(-1).numpy())
    terminal = mdp.terminal[0].reshape(-1).numpy()
    live_cells = [c for c in valid_cells if not terminal[c]]
    for _ in range(n):
        s = int(rng.choice(live_cells))
        seq, acts = [s], []
        L = length if not horizon_tail else int(rng.integers(2, length + 1))
        while len(seq) < L and not terminal[seq[-1]]:
            nxt, prob = mdp.successors_at(torch.tensor([0]), torch.tensor([seq[-1]]))
            avail = np.flatnonzero(prob[0].sum(-1).numpy() > 0)
            a = int(rng.choice(avail))
            k = int(rng.choice(np.flatnonzero(prob[0, a].numpy() > 0)))
            acts.append(a)
            seq.append(int(nxt[0, a, k]))
        states.append(seq)
        actions.append(acts)
    return states, actions


@given(st.integers(0, 2**31 - 1), st.sampled_from([4, 8]), st.booleans(), st.booleans())
def test_autograd_of_log_likelihood_equals_expert_minus_expected_visitation(
    seed, connectivity, goals, varlen
):
    """Lesson, Section 5 / Problem 3 (deterministic, finite horizon): the gradient of the mean
    demonstration log-likelihood is D_E - D, with each demonstration started at its own state and
    planned over its own horizon."""
    rng = np.random.default_rng(seed)
    passable, g = random_grid(rng, 4, 4, goal_prob=0.15 if goals else 0.0)
    mdp = GridMDP(torch.from_numpy(passable), connectivity, goals=None if g is None else torch.from_numpy(g))
    if not (mdp.state_mask & ~mdp.terminal).any():
        return
    states, _ = _random_walks(rng, mdp, 3, 5, horizon_tail=varlen)
    demos = Trajectories.from_lists(states)
    T = demos.max_length
    R = torch.from_numpy(rng.normal(size=(1, 4, 4))).requires_grad_(True)
    ll = demo_log_likelihood(mdp, R, demos, horizon=T).mean()
    (grad,) = torch.autograd.grad(ll, R)
    with torch.no_grad():
        plan = soft_value_iteration(mdp, R, horizon=T)
        D = expected_visitation(plan, demos.starts(mdp, T))
    D_E = demos.visitation(mdp, dtype=torch.float64)
    assert torch.allclose(grad, (D_E - D) * mdp.state_mask, atol=1e-10)


@pytest.mark.parametrize("sa", [False, True])
@pytest.mark.parametrize("horizon", [6, None])
@pytest.mark.parametrize("method", ["log", "auto"])
def test_maxent_loss_gradient_is_exactly_expected_minus_expert(sa, horizon, method):
    rng = np.random.default_rng(1)
    passable, goals = random_grid(rng, 5, 5, goal_prob=0.1)
    mdp = GridMDP(torch.from_numpy(passable), 8, slip=0.0 if horizon else 0.2, goals=torch.from_numpy(goals))
    states, actions = _random_walks(rng, mdp, 4, 6)
    demos = Trajectories.from_lists(states, actions=actions)
    gamma = None if horizon else 0.9
    shape = (1, 9, 5, 5) if sa else (1, 5, 5)
    R = torch.from_numpy(rng.normal(size=shape)).requires_grad_(True)
    starts = demos.starts(mdp, horizon)
    expert = demos.visitation(mdp, gamma=gamma or 1.0, per_action=sa, dtype=torch.float64)
    loss, details = maxent_loss(
        mdp, R, expert, starts, horizon=horizon, gamma=gamma, tol=1e-13, return_details=True, method=method
    )
    loss.backward()
    with torch.no_grad():
        plan = soft_value_iteration(mdp, R, horizon=horizon, gamma=gamma, tol=1e-13)
        D = expected_visitation(plan, starts, per_action=sa, tol=1e-15)
    mask = mdp.state_mask.unsqueeze(1) if sa else mdp.state_mask
    assert torch.allclose(R.grad, (D - expert) * mask, atol=1e-10)
    assert torch.allclose(details["visitation"], D, atol=1e-10)


@pytest.mark.parametrize("horizon", [4, None])
def test_maxent_loss_matches_finite_differences(horizon):
    rng = np.random.default_rng(2)
    passable, _ = random_grid(rng, 3, 3)
    mdp = GridMDP(torch.from_numpy(passable), 4, slip=0.2)
    states, _ = _random_walks(rng, mdp, 2, 4)
    demos = Trajectories.from_lists(states)
    gamma = None if horizon else 0.8
    expert = demos.visitation(mdp, gamma=gamma or 1.0, dtype=torch.float64)
    starts = demos.starts(mdp, horizon)
    R = torch.from_numpy(rng.normal(size=(1, 3, 3))).requires_grad_(True)

    def f(r):
        return maxent_loss(mdp, r, expert, starts, horizon=horizon, gamma=gamma, tol=1e-14)

    assert torch.autograd.gradcheck(f, (R,), eps=1e-6, atol=1e-6)


def test_demo_log_likelihood_gradcheck_and_stochastic_lattice():
    rng = np.random.default_rng(4)
    lat = random_lattice(rng, n_states=5, n_actions=2, n_outcomes=2, terminal_prob=0.0, unavailable_prob=0.0)
    mdp = TabularMDP(torch.from_numpy(lat["next_state"]), torch.from_numpy(lat["prob"]))
    states, actions = _random_walks(rng, mdp, 3, 4)
    for acts in (None, actions):
        demos = Trajectories.from_lists(states, actions=acts)
        for kw in ({"horizon": 4}, {"gamma": 0.7}):
            R = torch.from_numpy(rng.normal(size=(1, 5))).requires_grad_(True)
            assert torch.autograd.gradcheck(
                lambda r, kw=kw, demos=demos: demo_log_likelihood(mdp, r, demos, tol=1e-14, **kw),
                (R,),
                eps=1e-6,
                atol=1e-6,
            )


@pytest.mark.parametrize("slip", [0.0, 0.3])
@pytest.mark.parametrize("with_actions", [False, True])
def test_demo_log_likelihood_equals_brute_force_probability(slip, with_actions):
    rng = np.random.default_rng(int(slip * 10) + with_actions)
    passable, goals = random_grid(rng, 4, 4, goal_prob=0.1)
    mdp = GridMDP(torch.from_numpy(passable), 8, "stay", slip, goals=torch.from_numpy(goals))
    dense = dense_grid(passable, 8, "stay", slip, goals)
    states, actions = _random_walks(rng, mdp, 4, 5, horizon_tail=True)
    demos = Trajectories.from_lists(states, actions=actions if with_actions else None)
    T = 5
    R = rng.normal(size=(4, 4))
    ll = demo_log_likelihood(mdp, torch.from_numpy(R)[None], demos, horizon=T)
    _, LP = dense_soft_vi(dense, R.reshape(-1), T)
    for i, seq in enumerate(states):
        t0 = T - len(seq)
        ref = 0.0
        for k in range(len(seq) - 1):
            s, s2, t = seq[k], seq[k + 1], t0 + k
            pi = np.exp(LP[t, s])
            if with_actions:
                a = actions[i][k]
                ref += np.log(pi[a] * dense.P[s, a, s2])
            else:
                ref += np.log(np.sum(pi * dense.P[s, :, s2]))
        assert abs(float(ll[i]) - ref) < 1e-9


def test_demonstration_errors():
    mdp = GridMDP(torch.tensor([[True, False], [True, True]]), 8)
    with pytest.raises(ValueError, match="impassable"):
        demo_log_likelihood(mdp, torch.zeros(1, 2, 2), Trajectories.from_lists([[0, 1]]), horizon=3)
    with pytest.raises(ValueError, match="horizon"):
        demo_log_likelihood(mdp, torch.zeros(1, 2, 2), Trajectories.from_lists([[0, 2, 3, 2]]), horizon=3)
    with pytest.raises(ValueError, match="outside"):
        demo_log_likelihood(mdp, torch.zeros(1, 2, 2), Trajectories.from_lists([[0, 9]]), horizon=3)
    with pytest.raises(ValueError, match="empty"):
        Trajectories.from_lists([[]])
    goal = GridMDP(torch.ones(1, 3, dtype=torch.bool), 4, goals=torch.tensor([[False, True, False]]))
    with pytest.raises(ValueError, match="terminal"):
        demo_log_likelihood(goal, torch.zeros(1, 1, 3), Trajectories.from_lists([[0, 1, 2]]), horizon=3)
