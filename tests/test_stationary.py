"""The implicit-gradient stationary likelihood equals autograd through discounted soft value
iteration (float64), on grids with and without slip, state and state-action rewards, recorded and
missing actions, batches of maps and lattices; and its value is demo_log_likelihood's."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import Trajectories, demo_log_likelihood
from deep_irl.planning.stationary import stationary_nll
from deep_irl.testing import random_grid, random_lattice


def _walks(rng, mdp, b, n, max_len, with_actions, drop):
    states, actions = [], []
    cells = np.flatnonzero(mdp.state_mask[b].reshape(-1).numpy())
    for _ in range(n):
        seq, acts = [int(rng.choice(cells))], []
        for _ in range(int(rng.integers(1, max_len))):
            nxt, prob = mdp.successors_at(torch.tensor([b]), torch.tensor([seq[-1]]))
            avail = np.flatnonzero(prob[0].sum(-1).numpy() > 0)
            a = int(rng.choice(avail))
            j = int(rng.choice(np.flatnonzero(prob[0, a].numpy() > 0)))
            acts.append(-1 if rng.random() < drop else a)
            seq.append(int(nxt[0, a, j]))
        # a final recorded action at the last state (what a logger writes), sometimes
        if with_actions and rng.random() < 0.5:
            acts.append(
                0 if mdp.successors_at(torch.tensor([b]), torch.tensor([seq[-1]]))[1][0, 0].sum() > 0 else -1
            )
        states.append(seq)
        actions.append(acts)
    return states, actions


def _autograd_nll(mdp, r, demos, w, gamma):
    ll = demo_log_likelihood(mdp, r, demos, gamma=gamma, tol=1e-14)
    return -(ll * w).sum()


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.sampled_from([4, 8]),
    st.sampled_from([0.0, 0.3]),
    st.booleans(),
    st.booleans(),
)
def test_implicit_gradient_equals_autograd_on_grids(seed, connectivity, slip, state_action, with_actions):
    rng = np.random.default_rng(seed)
    B, A = 2, connectivity + 1
    passable = torch.from_numpy(np.stack([random_grid(rng, 4, 5)[0] for _ in range(B)]))
    mdp = GridMDP(passable, connectivity, invalid="stay", slip=slip)
    states, actions, batch = [], [], []
    for b in range(B):
        s, a = _walks(rng, mdp, b, 3, 5, with_actions, drop=0.3)
        states += s
        actions += a
        batch += [b] * len(s)
    demos = Trajectories.from_lists(states, batch=batch, actions=actions if with_actions else None)
    w = torch.from_numpy(rng.uniform(0.1, 1.0, size=len(states)))
    shape = (B, A, 4, 5) if state_action else (B, 4, 5)
    r = torch.from_numpy(rng.normal(size=shape)).requires_grad_(True)
    gamma = 0.8

    ref = _autograd_nll(mdp, r, demos, w, gamma)
    (g_ref,) = torch.autograd.grad(ref, r)
    loss = stationary_nll(mdp, r, demos, w, gamma=gamma, tol=1e-13)
    (g,) = torch.autograd.grad(loss, r)
    assert abs(float(loss.detach()) - float(ref.detach())) < 1e-9
    assert torch.allclose(g, g_ref, atol=1e-8, rtol=1e-7), float((g - g_ref).abs().max())


def test_implicit_gradient_on_a_stochastic_lattice_and_float32_network_dtype():
    rng = np.random.default_rng(3)
    lat = random_lattice(rng, n_states=6, n_actions=3, n_outcomes=2, terminal_prob=0.0, unavailable_prob=0.2)
    mdp = TabularMDP(torch.from_numpy(lat["next_state"]), torch.from_numpy(lat["prob"]))
    states, actions = _walks(rng, mdp, 0, 4, 5, True, drop=0.0)
    demos = Trajectories.from_lists(states, actions=actions)
    w = torch.full((len(states),), 0.25, dtype=torch.float64)
    r = torch.from_numpy(rng.normal(size=(1, 6))).requires_grad_(True)
    (g_ref,) = torch.autograd.grad(_autograd_nll(mdp, r, demos, w, 0.9), r)
    r32 = r.detach().float().requires_grad_(True)
    loss = stationary_nll(mdp, r32, demos, w.float(), gamma=0.9)
    assert loss.dtype == torch.float32
    (g,) = torch.autograd.grad(loss, r32)
    assert g.dtype == torch.float32
    assert torch.allclose(g.double(), g_ref, atol=1e-5)


def test_refuses_what_it_does_not_cover():
    mdp = GridMDP(torch.ones(3, 3, dtype=torch.bool), 4, goals=torch.eye(3, dtype=torch.bool))
    demos = Trajectories.from_lists([[1, 2]])
    with pytest.raises(ValueError, match="terminal"):
        stationary_nll(mdp, torch.zeros(1, 3, 3), demos, torch.ones(1), gamma=0.9)
    mdp = GridMDP(torch.ones(3, 3, dtype=torch.bool), 4)
    with pytest.raises(ValueError, match="gamma"):
        stationary_nll(mdp, torch.zeros(1, 3, 3), demos, torch.ones(1), gamma=1.0)
    with pytest.raises(ValueError, match="non-negative"):
        stationary_nll(mdp, torch.zeros(1, 3, 3), demos, -torch.ones(1), gamma=0.9)


def test_the_likelihood_objective_trains_with_a_discounted_planner(tmp_path):
    """planner.horizon=null + objective=likelihood takes the implicit gradient (no graph through
    the fixed point): a short run descends and ends with finite held-out metrics."""
    from deep_irl.app.train import compose_config, run

    cfg = compose_config(
        [
            "experiment=objectworld",
            "debug=fast",
            "planner.horizon=null",
            "planner.align=end",
            "data.augment=none",
            "trainer.steps=6",
            "trainer.eval_train=false",
            "logger.enabled=false",
        ]
    )
    res = run(cfg, tmp_path)
    losses = [row["loss"] for row in res.history]
    assert len(losses) == 6 and all(np.isfinite(losses)) and losses[-1] < losses[0]
    assert np.isfinite(res.metrics["test/evd"]) and np.isfinite(res.metrics["test/nll"])
