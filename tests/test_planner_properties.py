"""Properties of the planner: the lesson's propositions (sections 2-5 and its problems) as
hypothesis tests, batching and padding invariance, numerical range, and the partition fast path's
fallback."""

import warnings

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from deep_irl.mdp import GridMDP, TabularMDP, pad_maps
from deep_irl.planning import (
    ConvergenceWarning,
    expected_visitation,
    soft_backup,
    soft_value_iteration,
)
from deep_irl.planning.soft_vi import normalize_reward
from deep_irl.testing import dense_grid, random_grid, random_lattice

seeds = st.integers(0, 2**31 - 1)


def _grid(seed, h=4, w=4, slip=0.0, invalid="mask", connectivity=8):
    rng = np.random.default_rng(seed)
    passable, _ = random_grid(rng, h, w)
    return rng, GridMDP(torch.from_numpy(passable), connectivity, invalid, slip)


def _start(rng, mdp):
    s = torch.from_numpy(rng.random((1, *mdp.state_shape))) * mdp.state_mask
    return s / s.sum()


@given(seeds, st.sampled_from([0.5, 0.9]), st.sampled_from([0.0, 0.3]), st.booleans())
def test_occupancy_identity_J_equals_normalised_occupancy_sum(seed, gamma, slip, sa):
    """Lesson, Prop. 2.1 / Problem 1: J(pi; R) = 1/(1-gamma) sum_{s,a} d_pi(s,a) R(s,a) with
    d_pi = (1-gamma) sum_t gamma^t Pr(s_t=s, a_t=a). J is computed independently by solving the
    Bellman equation of the policy (a dense linear system)."""
    rng, mdp = _grid(seed, slip=slip)
    A = mdp.n_actions
    R = torch.from_numpy(rng.normal(size=(1, A, 4, 4) if sa else (1, 4, 4)))
    plan = soft_value_iteration(mdp, R, gamma=gamma, tol=1e-13)
    start = _start(rng, mdp)
    d = (1 - gamma) * expected_visitation(plan, start, per_action=True, tol=1e-15)
    R_sa = R if sa else R.unsqueeze(1).expand(1, A, 4, 4)
    J_occ = float((d * R_sa).sum()) / (1 - gamma)
    # Policy evaluation: V = r_pi + gamma P_pi V, with P from the dense reference.
    P = dense_grid(mdp.state_mask[0].numpy(), 8, "mask", slip).P
    pi = plan.policy()[0].reshape(A, -1).numpy()
    valid = mdp.state_mask.reshape(-1).numpy()
    P_pi = np.einsum("as,sap->sp", pi, P) * valid[:, None]
    r_pi = (pi * R_sa[0].reshape(A, -1).numpy()).sum(0) * valid
    V = np.linalg.solve(np.eye(16) - gamma * P_pi, r_pi)
    J_bellman = float(start.reshape(-1).numpy() @ V)
    assert abs(J_occ - J_bellman) < 1e-8 * max(1.0, abs(J_bellman))
    # d is a distribution: it sums to 1 (no goals, so no mass leaves).
    assert abs(float(d.sum()) - 1.0) < 1e-10


@given(
    seeds,
    st.sampled_from([0.3, 0.9, 0.99]),
    st.sampled_from([0.0, 0.3]),
    st.sampled_from(["grid", "lattice"]),
)
def test_soft_bellman_operator_is_a_gamma_contraction(seed, gamma, slip, form):
    """Lesson, Problem 5: ||T V1 - T V2||_inf <= gamma ||V1 - V2||_inf."""
    rng = np.random.default_rng(seed)
    if form == "grid":
        _, mdp = _grid(seed, slip=slip)
        shape = (1, 4, 4)
    else:
        lat = random_lattice(rng, n_states=6, n_actions=3, n_outcomes=2)
        mdp = TabularMDP(
            torch.from_numpy(lat["next_state"]),
            torch.from_numpy(lat["prob"]),
            torch.from_numpy(lat["available"]),
        )
        shape = (1, 6)
    R = normalize_reward(mdp, torch.from_numpy(rng.normal(size=shape)))
    v1 = torch.from_numpy(rng.normal(scale=5, size=shape)) * mdp.state_mask
    v2 = torch.from_numpy(rng.normal(scale=5, size=shape)) * mdp.state_mask
    lhs = (soft_backup(mdp, R, v1, gamma) - soft_backup(mdp, R, v2, gamma)).abs().max()
    rhs = gamma * (v1 - v2).abs().max()
    assert float(lhs) <= float(rhs) + 1e-12


@given(seeds, st.sampled_from([4, 8]), st.booleans())
def test_batched_equals_per_map_and_padding_changes_nothing(seed, connectivity, goals):
    rng = np.random.default_rng(seed)
    maps, rewards, goal_maps = [], [], []
    for h, w in [(3, 4), (5, 3), (4, 4)]:
        p, g = random_grid(rng, h, w, goal_prob=0.2 if goals else 0.0)
        maps.append(torch.from_numpy(p))
        goal_maps.append(torch.from_numpy(g) if goals else torch.zeros(h, w, dtype=torch.bool))
        rewards.append(torch.from_numpy(rng.normal(size=(h, w))))
    batch = GridMDP(pad_maps(maps), connectivity, goals=pad_maps(goal_maps))
    # Padding holds garbage rewards: they must not matter.
    R = pad_maps(rewards, value=float("nan"))
    starts = pad_maps([m.double() / m.sum() for m in maps], value=0.0)
    plan = soft_value_iteration(batch, R, horizon=5)
    D = expected_visitation(plan, starts)
    assert torch.isfinite(plan.values).all() and torch.isfinite(D).all()
    for b, (m, g, r) in enumerate(zip(maps, goal_maps, rewards, strict=False)):
        single = GridMDP(m, connectivity, goals=g)
        p1 = soft_value_iteration(single, r.unsqueeze(0), horizon=5)
        d1 = expected_visitation(p1, (m.double() / m.sum()).unsqueeze(0))
        h, w = m.shape
        assert torch.allclose(plan.values[:, b, :h, :w], p1.values[:, 0], atol=1e-12)
        assert torch.allclose(D[b, :h, :w], d1[0], atol=1e-12)
        outside = torch.ones_like(D[b], dtype=torch.bool)
        outside[:h, :w] = False
        assert not D[b][outside].any()


@pytest.mark.parametrize("scale", [1e3, -1e3])
def test_no_overflow_for_large_rewards(scale):
    rng = np.random.default_rng(0)
    passable, goals = random_grid(rng, 6, 6, goal_prob=0.1)
    mdp = GridMDP(torch.from_numpy(passable), 8, goals=torch.from_numpy(goals))
    R = torch.from_numpy(scale * rng.random((1, 6, 6)))
    start = _start(rng, mdp)
    for dtype in (torch.float32, torch.float64):
        for kw in ({"horizon": 12}, {"gamma": 0.999, "tol": 1e-3 if dtype == torch.float32 else 1e-6}):
            plan = soft_value_iteration(mdp, R.to(dtype), **kw)
            D = expected_visitation(plan, start.to(dtype), tol=1e-6)
            assert torch.isfinite(plan.values).all(), kw
            assert torch.isfinite(D).all(), kw
            assert torch.isfinite(plan.log_policy(0 if "horizon" in kw else None)).any()


def test_float32_agrees_with_float64():
    rng = np.random.default_rng(1)
    passable, goals = random_grid(rng, 10, 12, goal_prob=0.05)
    mdp = GridMDP(torch.from_numpy(passable), 8, goals=torch.from_numpy(goals))
    R = torch.from_numpy(-rng.random((1, 10, 12)) * 2)
    start = _start(rng, mdp)
    for method in ("log", "partition"):
        p64 = soft_value_iteration(mdp, R, horizon=20, method=method)
        p32 = soft_value_iteration(mdp, R.float(), horizon=20, method=method)
        assert torch.allclose(p32.values.double(), p64.values, atol=1e-4, rtol=1e-5)
        d64 = expected_visitation(p64, start)
        d32 = expected_visitation(p32, start.float())
        assert torch.allclose(d32.double(), d64, atol=1e-5)


def test_discounted_convergence_is_reported_and_warned():
    _, mdp = _grid(3)
    R = torch.randn(1, 4, 4, dtype=torch.float64)
    plan = soft_value_iteration(mdp, R, gamma=0.9, tol=1e-10)
    assert plan.converged and plan.residual <= 1e-10 and plan.iterations > 10
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        short = soft_value_iteration(mdp, R, gamma=0.9, tol=1e-10, max_iter=5)
    assert not short.converged and short.iterations == 5 and short.residual > 1e-10


def test_partition_falls_back_when_float32_range_is_exceeded():
    """A 64 x 64 block of cost 10 inside a 128 x 128 map: within one block of steps of the
    per-cell offsets its Z falls ~e^-80 behind (float32 holds e^-69). The partition form must
    notice and the result must equal log space. (Before the per-cell offsets, cost 5 was enough
    to leave the float32 range; see the next test.)"""
    N, T = 128, 256
    passable = torch.ones(1, N, N, dtype=torch.bool)
    R = torch.full((1, N, N), -0.1)
    R[0, 32:96, 32:96] = -10.0
    mdp = GridMDP(passable, 8)
    start = torch.zeros(1, N, N)
    start[0, 64, 64] = 1.0
    from deep_irl.planning import partition

    plan, ok = partition.plan(mdp, R, T)
    assert plan is None and not ok.any()  # the fast path refuses
    auto = soft_value_iteration(mdp, R, horizon=T, method="auto")
    log = soft_value_iteration(mdp, R, horizon=T, method="log")
    assert auto.method == "log"
    assert torch.isfinite(auto.values).all()
    assert torch.equal(auto.values, log.values)
    D = expected_visitation(auto, start)
    assert torch.isfinite(D).all() and abs(float(D.sum()) - T) < 1e-2
    # The same map in float64 is within range: partition applies and agrees with log space.
    p64 = soft_value_iteration(mdp, R.double(), horizon=T, method="partition")
    assert p64.method == "partition"
    assert torch.allclose(p64.values.float(), log.values, rtol=1e-4, atol=1e-2)


def test_partition_holds_steep_maps_in_float32():
    """The map that used to leave the float32 range (a 64 x 64 block of cost 5, 128 x 128,
    T = 256) stays in range with per-cell offsets: no replanning, and log space agrees."""
    N, T = 128, 256
    R = torch.full((1, N, N), -0.1)
    R[0, 32:96, 32:96] = -5.0
    mdp = GridMDP(torch.ones(1, N, N, dtype=torch.bool), 8)
    start = torch.zeros(1, N, N)
    start[0, 64, 64] = 1.0
    fast = soft_value_iteration(mdp, R, horizon=T)
    log = soft_value_iteration(mdp, R, horizon=T, method="log")
    assert fast.method == "partition" and fast.fallback is None
    assert torch.allclose(fast.values, log.values, rtol=1e-5, atol=1e-3)
    assert torch.allclose(expected_visitation(fast, start), expected_visitation(log, start), atol=1e-4)


def test_partition_handles_walled_off_pockets():
    """Disconnected pockets have fewer paths and fall behind the rest of the map by a factor
    that grows with T; the per-cell offsets keep the partition form exact."""
    passable = torch.ones(1, 40, 40, dtype=torch.bool)
    passable[0, 10, :] = False  # a wall splits the map into two components
    passable[0, 30:33, 30:33] = False
    passable[0, 31, 31] = True  # a one-cell pocket
    mdp = GridMDP(passable, 8)
    R = -torch.rand(1, 40, 40, dtype=torch.float64)
    fast = soft_value_iteration(mdp, R, horizon=200, method="partition")
    log = soft_value_iteration(mdp, R, horizon=200, method="log")
    assert fast.method == "partition"
    assert torch.allclose(fast.values, log.values, atol=1e-8)


def test_partition_is_used_by_default_only_without_a_graph():
    _, mdp = _grid(5)
    R = torch.randn(1, 4, 4, dtype=torch.float64, requires_grad=True)
    assert soft_value_iteration(mdp, R, horizon=4).method == "log"
    with torch.no_grad():
        assert soft_value_iteration(mdp, R, horizon=4).method == "partition"
    with pytest.raises(ValueError, match="does not apply"):
        soft_value_iteration(mdp, R.detach(), gamma=0.9, method="partition")


def test_input_errors_are_clear():
    _, mdp = _grid(2)
    with pytest.raises(ValueError, match="reward must be"):
        soft_value_iteration(mdp, torch.zeros(2, 4, 4), horizon=3)
    with pytest.raises(ValueError, match="gamma"):
        soft_value_iteration(mdp, torch.zeros(1, 4, 4))
    with pytest.raises(ValueError, match="horizon"):
        soft_value_iteration(mdp, torch.zeros(1, 4, 4), horizon=0)
    plan = soft_value_iteration(mdp, torch.zeros(1, 4, 4), horizon=3)
    wall = (~mdp.state_mask).nonzero()
    if len(wall):
        bad = torch.zeros(1, 4, 4)
        bad[0, wall[0, 1], wall[0, 2]] = 1.0
        with pytest.raises(ValueError, match="impassable"):
            expected_visitation(plan, bad)
    with pytest.raises(ValueError, match="non-negative"):
        expected_visitation(plan, -mdp.state_mask.double())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_matches_cpu():
    rng, mdp = _grid(4, 8, 8)
    R = torch.from_numpy(rng.normal(size=(1, 8, 8)))
    start = _start(rng, mdp)
    cpu = expected_visitation(soft_value_iteration(mdp, R, horizon=6), start)
    g = mdp.to("cuda")
    gpu = expected_visitation(soft_value_iteration(g, R.cuda(), horizon=6), start.cuda())
    assert torch.allclose(gpu.cpu(), cpu, atol=1e-10)


def test_warnings_are_not_raised_on_normal_use():
    _, mdp = _grid(6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        soft_value_iteration(mdp, torch.randn(1, 4, 4), gamma=0.9)


@given(seeds, st.sampled_from([0.5, 0.9]), st.integers(1, 4))
def test_linear_reward_value_is_theta_dot_feature_expectations(seed, gamma, k):
    """Lesson, Problem 2: with R = theta . phi, J(pi; R) = theta . mu(pi) / (1 - gamma), where
    mu(pi) = sum_s d_pi(s) phi(s) with d normalised by (1 - gamma); and (Problem 3) the gradient of
    log Z with respect to theta is the model's feature expectation, by autograd."""
    rng, mdp = _grid(seed, slip=0.2)
    phi = torch.from_numpy(rng.normal(size=(1, k, 4, 4)))
    theta = torch.from_numpy(rng.normal(size=k)).requires_grad_(True)
    R = torch.einsum("c,bc...->b...", theta, phi)
    start = _start(rng, mdp)
    with torch.no_grad():
        plan = soft_value_iteration(mdp, R.detach(), gamma=gamma, tol=1e-13)
        d = (1 - gamma) * expected_visitation(plan, start, tol=1e-15)
        mu = (phi * d.unsqueeze(1)).flatten(2).sum(-1)[0]
        J = float((d * R.detach()).sum()) / (1 - gamma)
    assert abs(J - float(theta.detach() @ mu) / (1 - gamma)) < 1e-9
    from deep_irl.planning import maxent_loss

    zero = torch.zeros_like(R)
    logz = maxent_loss(mdp, R, zero, start, gamma=gamma, tol=1e-13)  # = log Z with no expert term
    (g,) = torch.autograd.grad(logz, theta)
    assert torch.allclose(g, mu / (1 - gamma), atol=1e-8)


def test_partition_replans_only_the_maps_out_of_range():
    """One map in range and one not, in one batch: the first keeps the fast path, the second is
    replanned in log space, and both equal a pure log-space plan."""
    N, T = 96, 192
    passable = torch.ones(2, N, N, dtype=torch.bool)
    R = torch.full((2, N, N), -0.1)
    R[1, 20:76, 20:76] = -10.0  # out of float32 range (as above)
    mdp = GridMDP(passable, 8)
    start = torch.zeros(2, N, N)
    start[:, N // 2, N // 2] = 1.0
    start[0, 3, 3] = 0.5
    fast = soft_value_iteration(mdp, R, horizon=T)
    assert fast.method == "partition" and fast.fallback.maps.tolist() == [1]
    log = soft_value_iteration(mdp, R, horizon=T, method="log")
    assert torch.allclose(fast.values, log.values, rtol=1e-5, atol=1e-3)
    for per_action in (False, True):
        a = expected_visitation(fast, start, per_action=per_action)
        b = expected_visitation(log, start, per_action=per_action)
        assert torch.isfinite(a).all() and torch.allclose(a, b, atol=1e-4)
