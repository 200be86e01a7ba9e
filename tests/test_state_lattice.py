"""StateLatticeMDP against a brute-force dense build from the same primitive file (float64, 1e-9):
values, policies, state and state-action visitations, log Z; finite horizon and discounted, with
goal poses / goal cells, state and state-action rewards, with and without *stay*. Gradients of the
objectives by finite differences; the occupancy identity as a hypothesis property, the
operators' adjointness on fixed random fields."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deep_irl.mdp import StateLatticeMDP, generate_primitives
from deep_irl.mdp.primitives import parse_primitives
from deep_irl.planning import (
    Starts,
    Trajectories,
    demo_log_likelihood,
    expected_visitation,
    log_partition,
    maxent_loss,
    soft_value_iteration,
    value_iteration,
)
from deep_irl.testing import dense_soft_vi, dense_visitation
from deep_irl.testing.lattice_dense import dense_state_lattice

TOL = 1e-9
H, W = 6, 7


def _doc(reverse=True):
    return json.loads(generate_primitives(8, 1.0, 0.5, turns=(1,), reverse=reverse).dumps())


DOC = _doc()
PRIMS = parse_primitives(DOC, "test")


def _map(rng, wall=0.15):
    p = rng.random((H, W)) > wall
    p[2:4, 2:5] = True
    return p


def _problem(seed, goals, stay):
    rng = np.random.default_rng(seed)
    passable = _map(rng)
    g_pose = g_cell = None
    if goals == "poses":
        g_pose = (rng.random((8, H, W)) < 0.05) & passable
    elif goals == "cells":
        g_cell = (rng.random((H, W)) < 0.06) & passable
    mdp = StateLatticeMDP(
        torch.from_numpy(passable),
        PRIMS,
        goals=None if g_pose is None else torch.from_numpy(g_pose),
        goal_cells=None if g_cell is None else torch.from_numpy(g_cell),
        stay=stay,
    )
    dense = dense_state_lattice(passable, DOC, g_pose, g_cell, stay)
    return rng, mdp, dense


CASES = [
    (goals, sa, horizon, stay)
    for goals in ("none", "poses", "cells")
    for sa in (False, True)
    for horizon in (6, 19, None)
    for stay in (False, True)
    if not (stay and goals == "cells")
]


@pytest.mark.parametrize("goals,sa,horizon,stay", CASES)
def test_state_lattice_matches_dense_reference(goals, sa, horizon, stay):
    rng, mdp, dense = _problem(CASES.index((goals, sa, horizon, stay)), goals, stay)
    A, S = mdp.n_actions, mdp.n_states
    assert mdp.state_mask.reshape(-1).numpy().tolist() == dense.valid.tolist()
    assert (
        mdp.available[0].reshape(A, S).numpy().T.tolist()
        == (dense.available & ~dense.terminal[:, None]).tolist()
    )
    reward_np = rng.normal(size=(A, *mdp.state_shape) if sa else mdp.state_shape)
    reward = torch.from_numpy(reward_np).unsqueeze(0)
    gamma = None if horizon else 0.7
    plan = soft_value_iteration(mdp, reward, horizon=horizon, gamma=gamma, tol=1e-14)
    # Finite horizon: the partition form (one fused multiply-add per primitive; at T = 19 its
    # per-state offsets are renewed twice); discounted: log space.
    assert plan.method == ("partition" if horizon else "log")
    flat_r = reward_np.reshape(A, S) if sa else reward_np.reshape(S)
    V, LP = dense_soft_vi(dense, flat_r, horizon, 1.0 if horizon else gamma, tol=1e-14)
    assert np.abs(plan.values.numpy().reshape(V.shape) - V).max() < TOL
    live = dense.valid & ~dense.terminal
    for t in range(horizon) if horizon else [None]:
        lp = plan.log_policy(t)[0].reshape(A, S).numpy().T
        ref = LP[t] if horizon else LP
        assert np.allclose(np.exp(lp[live]), np.exp(ref[live]), atol=TOL, rtol=0)
    start = rng.random(S) * dense.valid
    start /= start.sum()
    st0 = torch.from_numpy(start).view(1, *mdp.state_shape)
    D = expected_visitation(plan, st0, tol=1e-15)
    Dsa = expected_visitation(plan, st0, per_action=True, tol=1e-15)
    Dd, Dsad = dense_visitation(dense, LP, start, horizon, 1.0 if horizon else gamma, tol=1e-16)
    assert np.abs(D.numpy().reshape(-1) - Dd).max() < TOL
    assert np.abs(Dsa.numpy().reshape(A, S) - Dsad).max() < TOL
    ref_logz = float(start @ (V[0] if horizon else V))
    assert abs(float(log_partition(plan, st0)[0]) - ref_logz) < TOL


def test_start_mass_at_later_steps_and_reach_goal_match_dense():
    """Demonstrations enter at T - L; with reach_goal only goal-reaching paths count (V_T = -inf)."""
    rng, mdp, dense = _problem(3, "cells", False)
    S = mdp.n_states
    reward_np = -rng.random((mdp.n_actions, *mdp.state_shape))
    plan = soft_value_iteration(mdp, torch.from_numpy(reward_np).unsqueeze(0), horizon=7, reach_goal=True)
    # dense: V_T = -inf, as in the planner's reach_goal semantics
    flat = reward_np.reshape(mdp.n_actions, S)
    V, LP = _dense_reach_goal(dense, flat, 7)
    v = plan.values.numpy().reshape(V.shape)
    fin = np.isfinite(V)
    assert np.array_equal(fin, np.isfinite(v))
    assert np.abs(v[fin] - V[fin]).max() < TOL
    reach = np.flatnonzero(np.isfinite(V[0]) & dense.valid & ~dense.terminal)
    later = np.isfinite(V[3]) & dense.valid & ~dense.terminal
    entries = [(0, int(reach[0]), 0.6), (3, int(np.flatnonzero(later)[-1]), 0.4)]
    starts = Starts(
        torch.zeros(2, dtype=torch.long),
        torch.tensor([e[1] for e in entries]),
        torch.tensor([e[2] for e in entries], dtype=torch.float64),
        torch.tensor([e[0] for e in entries]),
    )
    D = expected_visitation(plan, starts)
    s0 = np.zeros(S)
    s0[entries[0][1]] = 0.6
    s3 = np.zeros(S)
    s3[entries[1][1]] = 0.4
    Dd, _ = dense_visitation(dense, LP, s0, 7, 1.0, start_by_time={3: s3})
    assert np.abs(D.numpy().reshape(-1) - Dd).max() < TOL


def _dense_reach_goal(dense, r_sa, T):
    S, A = dense.available.shape
    live = dense.valid & ~dense.terminal
    V = np.zeros((T + 1, S))
    V[T] = np.where(dense.valid, -np.inf, 0.0)
    LP = np.zeros((T, S, A))
    for t in range(T - 1, -1, -1):
        for s in range(S):
            if not dense.valid[s]:
                continue
            if not live[s]:
                V[t, s] = 0.0
                continue
            q = np.array(
                [
                    r_sa[a, s] + (dense.P[s, a] @ np.where(dense.P[s, a] > 0, V[t + 1], 0.0))
                    if dense.available[s, a] and np.isfinite(V[t + 1][dense.P[s, a] > 0]).all()
                    else -np.inf
                    for a in range(A)
                ]
            )
            m = q.max()
            V[t, s] = m + np.log(np.exp(q - m).sum()) if np.isfinite(m) else -np.inf
            LP[t, s] = q - V[t, s] if np.isfinite(m) else -np.inf
    return V, LP


def test_operators_are_adjoint_and_successors_agree_with_expect():
    rng, mdp, _ = _problem(5, "poses", True)
    v = torch.from_numpy(rng.normal(size=(1, *mdp.state_shape))) * mdp.state_mask
    m = torch.from_numpy(rng.normal(size=(1, mdp.n_actions, *mdp.state_shape)))
    lhs = float((mdp.expect(v) * m).sum())
    rhs = float((v * mdp.push(m)).sum())
    assert abs(lhs - rhs) < 1e-10
    states = mdp.state_mask.reshape(-1).nonzero().squeeze(1)
    nxt, prob = mdp.successors_at(torch.zeros_like(states), states)
    ev = mdp.expect(v).reshape(mdp.n_actions, -1)[:, states].T
    assert torch.allclose((prob * v.reshape(-1)[nxt]).sum(-1), ev, atol=1e-12)


@pytest.mark.parametrize("stay", [False, True])
def test_fused_operators_agree_with_expect_and_push(stay):
    """expect_sum / push_weighted / accumulate_successor / scale_by_successor (the partition
    form's per-primitive multiply-adds) equal their (B, A, K, H, W) definitions via expect/push."""
    rng, mdp, _ = _problem(7, "poses", stay)
    A = mdp.n_actions
    v = torch.from_numpy(rng.random((1, *mdp.state_shape)))
    u = torch.from_numpy(rng.random((1, *mdp.state_shape)))
    w = torch.from_numpy(rng.random((1, A, *mdp.state_shape))) * mdp.available
    assert torch.allclose(mdp.expect_sum(v, w), (w * mdp.expect(v)).sum(1), atol=1e-12)
    assert torch.allclose(mdp.expect_sum(mdp.pad_states(v), w, padded=True), (w * mdp.expect(v)).sum(1))
    assert torch.allclose(mdp.push_weighted(u, w), mdp.push(w * u.unsqueeze(1)), atol=1e-12)
    buf = mdp.pad_states(torch.full_like(u, 7.0))  # a reused buffer: zeroed first
    assert torch.allclose(mdp.push_weighted(u, w, out=buf), mdp.push(w * u.unsqueeze(1)), atol=1e-12)
    acc = torch.ones_like(w)
    mdp.accumulate_successor(acc, u, v)
    avail = mdp.available
    assert torch.allclose(acc[avail], (1 + u.unsqueeze(1) * mdp.expect(v))[avail], atol=1e-12)
    scaled = mdp.scale_by_successor(w.clone(), v, u)
    assert torch.allclose(scaled, w * mdp.expect(v) * u.unsqueeze(1), atol=1e-12)


@pytest.mark.parametrize("sa", [False, True])
def test_float32_partition_form_agrees_with_log_space_over_long_horizons(sa):
    """T = 60 (7 renewals of the per-state offsets), goals and walls, float32: the partition form
    holds every map in range (no fallback) and agrees with log space."""
    rng = np.random.default_rng(21)
    maps = torch.from_numpy(np.stack([_map(rng) for _ in range(3)]))
    goals = torch.zeros(3, H, W, dtype=torch.bool)
    goals[1, 3, 3] = True
    mdp = StateLatticeMDP(maps, PRIMS, goal_cells=goals)
    shape = (3, mdp.n_actions, *mdp.state_shape) if sa else (3, *mdp.state_shape)
    R = -(0.1 + 2.0 * torch.rand(shape, generator=torch.Generator().manual_seed(3)))
    start = mdp.state_mask.float() / mdp.state_mask.sum((1, 2, 3), keepdim=True)
    fast = soft_value_iteration(mdp, R, horizon=60)
    slow = soft_value_iteration(mdp, R, horizon=60, method="log")
    assert fast.method == "partition" and fast.fallback is None
    for t in (0, 7, 30, 59):
        assert torch.allclose(fast.state_values(t), slow.state_values(t), rtol=1e-5, atol=1e-3), t
    for per_action in (False, True):
        d_fast = expected_visitation(fast, start, per_action=per_action)
        d_slow = expected_visitation(slow, start, per_action=per_action)
        assert torch.allclose(d_fast, d_slow, atol=2e-4), per_action
    # Maps without goals: one unit of start mass is somewhere at each of the 60 steps.
    d = expected_visitation(fast, start)
    assert torch.allclose(d[[0, 2]].sum((1, 2, 3)), torch.tensor([60.0, 60.0]), rtol=1e-5)


def test_batch_select_and_padding():
    rng = np.random.default_rng(11)
    maps = torch.from_numpy(np.stack([_map(rng) for _ in range(3)]))
    goals = torch.zeros(3, H, W, dtype=torch.bool)
    goals[:, 3, 3] = True
    mdp = StateLatticeMDP(maps, PRIMS, goal_cells=goals)
    R = -torch.rand(3, mdp.n_actions, *mdp.state_shape, dtype=torch.float64)
    plan = soft_value_iteration(mdp, R, horizon=5)
    sub = mdp.select([2, 0])
    p2 = soft_value_iteration(sub, R[[2, 0]], horizon=5)
    assert torch.allclose(plan.values[:, [2, 0]], p2.values, atol=1e-12)
    fresh = StateLatticeMDP(maps[[2, 0]], PRIMS, goal_cells=goals[[2, 0]])
    for name in ("state_mask", "terminal", "available", "choice_mask"):
        assert torch.equal(getattr(sub, name), getattr(fresh, name)), name


def _small_case(seed):
    rng, mdp, _ = _problem(seed, "cells", False)
    # a demonstration: a greedy rollout of the hard plan to a goal cell
    R = torch.from_numpy(-rng.random((1, mdp.n_actions, *mdp.state_shape)))
    hard = value_iteration(mdp, R, horizon=8, reach_goal=True)
    ok = (torch.isfinite(hard.values[0, 0]) & mdp.state_mask[0] & ~mdp.terminal[0]).reshape(-1)
    s = int(ok.nonzero()[0])
    states, actions = [s], []
    term = mdp.terminal.reshape(-1)
    t = 0
    while not bool(term[s]):
        a = int(hard.greedy[t, 0].reshape(-1)[s])
        nxt, _ = mdp.successors_at(torch.tensor([0]), torch.tensor([s]))
        actions.append(a)
        s = int(nxt[0, a, 0])
        states.append(s)
        t += 1
    return rng, mdp, Trajectories.from_lists([states], [0], [actions + [-1]])


def _directional_check(f, R, rng, n=3, eps=1e-6):
    """autograd's gradient of f at R against central differences along random directions."""
    (g,) = torch.autograd.grad(f(R), R)
    for _ in range(n):
        u = torch.from_numpy(rng.normal(size=R.shape))
        with torch.no_grad():
            fd = (f(R + eps * u) - f(R - eps * u)) / (2 * eps)
        assert abs(float((g * u).sum()) - float(fd)) < 1e-6 * max(1.0, abs(float(fd)))
    return g


def test_maxent_gradient_is_expected_minus_expert_and_matches_finite_differences():
    rng, mdp, demos = _small_case(7)
    T = 9
    demos.horizons = torch.tensor([T])
    expert = demos.visitation(mdp, per_action=True, dtype=torch.float64)
    starts = demos.starts(mdp, T)
    R = torch.from_numpy(-rng.random((1, mdp.n_actions, *mdp.state_shape))).requires_grad_(True)

    def f(r):
        return maxent_loss(mdp, r, expert, starts, horizon=T, reach_goal=True)

    g = _directional_check(f, R, rng)
    with torch.no_grad():
        plan = soft_value_iteration(mdp, R, horizon=T, reach_goal=True)
        D = expected_visitation(plan, starts, per_action=True)
    assert torch.allclose(g, D - expert, atol=1e-12)
    # demo_log_likelihood differentiates through log-space soft VI by autograd
    _directional_check(lambda r: demo_log_likelihood(mdp, r, demos, horizon=T, reach_goal=True).sum(), R, rng)
    # for deterministic dynamics the loss equals the demonstrations' NLL
    with torch.no_grad():
        nll = -demo_log_likelihood(mdp, R, demos, horizon=T, reach_goal=True).sum()
        assert abs(float(f(R)) - float(nll)) < 1e-9


@settings(max_examples=8)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.5, 0.8]), st.booleans(), st.booleans())
def test_occupancy_identity_on_the_lattice(seed, gamma, sa, stay):
    """J(pi; R) = 1/(1-gamma) sum_{s,a} d_pi(s,a) R(s,a) against the policy's Bellman equation
    solved densely (lesson, Prop. 2.1)."""
    rng, mdp, dense = _problem(seed % 1000, "none", stay)
    A, S = mdp.n_actions, mdp.n_states
    R = torch.from_numpy(rng.normal(size=(1, A, *mdp.state_shape) if sa else (1, *mdp.state_shape)))
    plan = soft_value_iteration(mdp, R, gamma=gamma, tol=1e-13)
    start = torch.from_numpy(rng.random((1, *mdp.state_shape))) * mdp.state_mask
    start = start / start.sum()
    d = (1 - gamma) * expected_visitation(plan, start, per_action=True, tol=1e-15)
    R_sa = R if sa else R.unsqueeze(1).expand(1, A, *mdp.state_shape)
    R_sa = R_sa * mdp.state_mask.unsqueeze(1)
    J_occ = float((d * R_sa).sum()) / (1 - gamma)
    pi = plan.policy()[0].reshape(A, S).numpy() * dense.valid
    P_pi = np.einsum("as,sap->sp", pi, dense.P)
    r_pi = (pi * R_sa[0].reshape(A, S).numpy()).sum(0)
    V = np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)
    J = float(start.reshape(-1).numpy() @ V)
    assert abs(J_occ - J) < 1e-8 * max(1.0, abs(J))
    assert abs(float(d.sum()) - 1.0) < 1e-10


def test_dead_ends_are_not_states():
    """A one-cell-wide dead-end corridor off an open yard: poses that drive into it cannot turn
    and are removed (forward-only primitives); the rest of the yard stays."""
    passable = np.zeros((14, 16), dtype=bool)
    passable[1:13, 1:12] = True
    passable[6, 12:15] = True  # the corridor
    doc = _doc(reverse=False)
    mdp = StateLatticeMDP(torch.from_numpy(passable), parse_primitives(doc, "fwd"))
    dense = dense_state_lattice(passable, doc)
    assert mdp.state_mask.reshape(-1).numpy().tolist() == dense.valid.tolist()
    assert not bool(mdp.state_mask[0, 0, 6, 13])  # facing into the corridor's end
    assert bool(mdp.state_mask[0, 4, 6, 13])  # facing out of it
    assert bool(mdp.state_mask[0, 0, 6, 6]) and bool(mdp.state_mask[0, 2, 10, 3])  # inside the yard
    assert bool((mdp.available.any(1) | ~mdp.state_mask).all())  # every state can move on
    assert torch.isfinite(
        soft_value_iteration(mdp, torch.zeros(1, *mdp.state_shape), horizon=30).values
    ).all()
