"""The planner against the brute-force dense reference: every combination of the grid rules and
both map forms agree to 1e-9 in float64 (values, policies, state and state-action visitations)."""

import itertools

import numpy as np
import pytest
import torch

from deep_irl.mdp import GridMDP
from deep_irl.planning import Starts, expected_visitation, log_partition, soft_value_iteration
from deep_irl.testing import (
    dense_grid,
    dense_soft_vi,
    dense_tabular,
    dense_visitation,
    lattice_mdp,
    random_grid,
    random_lattice,
)
from deep_irl.testing.bench_maps import FAMILIES, benchmark_maps

TOL = 1e-9
COMBOS = list(
    itertools.product([4, 8], ["mask", "stay"], [0.0, 0.3], [False, True], [6, None], [False, True])
)


def _compare(mdp, dense, reward_np, horizon, gamma, start_np, method, start_by_time=None):
    B = 1
    A = mdp.n_actions
    reward = torch.from_numpy(reward_np).unsqueeze(0)
    plan = soft_value_iteration(mdp, reward, horizon=horizon, gamma=gamma, tol=1e-14, method=method)
    assert plan.method == ("log" if method == "auto" and plan.method == "log" else plan.method)
    flat_r = reward_np.reshape(A, -1) if reward_np.ndim == len(mdp.state_shape) + 1 else reward_np.reshape(-1)
    V, LP = dense_soft_vi(dense, flat_r, horizon, 1.0 if gamma is None else gamma, tol=1e-14)
    assert np.abs(plan.values.numpy().reshape(V.shape) - V).max() < TOL
    steps = range(horizon) if horizon else [None]
    for t in steps:
        lp = plan.log_policy(t)[0].reshape(A, -1).numpy().T
        ref = LP[t] if horizon else LP
        live = dense.valid & ~dense.terminal
        assert np.allclose(np.exp(lp[live]), np.exp(ref[live]), atol=TOL, rtol=0)
    if start_by_time:
        entries = [(t, s, w) for t, dist in start_by_time.items() for s, w in enumerate(dist) if w > 0]
        entries += [(0, s, w) for s, w in enumerate(start_np) if w > 0]
        starts = Starts(
            torch.zeros(len(entries), dtype=torch.long),
            torch.tensor([e[1] for e in entries]),
            torch.tensor([e[2] for e in entries], dtype=torch.float64),
            torch.tensor([e[0] for e in entries]),
        )
    else:
        starts = torch.from_numpy(start_np).view(B, *mdp.state_shape)
    D = expected_visitation(plan, starts, tol=1e-15)
    Dsa = expected_visitation(plan, starts, per_action=True, tol=1e-15)
    Dd, Dsad = dense_visitation(
        dense, LP, start_np, horizon, 1.0 if gamma is None else gamma, tol=1e-16, start_by_time=start_by_time
    )
    assert np.abs(D.numpy().reshape(-1) - Dd).max() < TOL
    assert np.abs(Dsa.numpy().reshape(A, -1) - Dsad).max() < TOL
    # log Z = sum over start entries of V_t(s).
    logz = float(log_partition(plan, starts)[0])
    if horizon is None or not start_by_time:
        ref_logz = float(start_np @ (V[0] if horizon else V))
    else:
        ref_logz = float(start_np @ V[0]) + sum(float(dist @ V[t]) for t, dist in start_by_time.items())
    assert abs(logz - ref_logz) < TOL
    return plan


@pytest.mark.parametrize("connectivity,invalid,slip,goals,horizon,sa", COMBOS)
def test_grid_planner_matches_dense_reference(connectivity, invalid, slip, goals, horizon, sa):
    seed = COMBOS.index((connectivity, invalid, slip, goals, horizon, sa))
    rng = np.random.default_rng(seed)
    passable, goal_mask = random_grid(rng, 4, 5, goal_prob=0.2 if goals else 0.0)
    mdp = GridMDP(
        torch.from_numpy(passable),
        connectivity,
        invalid,
        slip,
        None if goal_mask is None else torch.from_numpy(goal_mask),
    )
    dense = dense_grid(passable, connectivity, invalid, slip, goal_mask)
    A = mdp.n_actions
    reward = rng.normal(size=(A, 4, 5) if sa else (4, 5))
    start = rng.random(20) * passable.reshape(-1)
    start /= start.sum()
    gamma = None if horizon else 0.9
    methods = ["log"]
    if horizon and slip == 0.0 and not sa:
        methods.append("partition")
    for method in methods:
        plan = _compare(mdp, dense, reward, horizon, gamma, start, method)
        assert plan.method == method


@pytest.mark.parametrize("outcomes", [1, 3])
@pytest.mark.parametrize("horizon", [5, 19, None])
@pytest.mark.parametrize("sa", [False, True])
def test_lattice_planner_matches_dense_reference(outcomes, horizon, sa):
    rng = np.random.default_rng(outcomes * 100 + (horizon or 0) + sa)
    lat = random_lattice(rng, n_states=8, n_actions=3, n_outcomes=outcomes)
    mdp = lattice_mdp(lat)
    dense = dense_tabular(**lat)
    reward = rng.normal(size=(3, 8) if sa else 8)
    start = rng.random(8)
    start /= start.sum()
    # The partition form covers deterministic tables with state and state-action rewards; at
    # horizon 19 its per-state offsets are renewed twice (every partition.BLOCK = 8 steps).
    methods = ["log"] + (["partition"] if horizon and outcomes == 1 else [])
    for method in methods:
        plan = _compare(mdp, dense, reward, horizon, None if horizon else 0.8, start, method)
        assert plan.method == method


@pytest.mark.parametrize("method", ["log", "partition"])
def test_start_mass_entering_at_later_steps(method):
    """Demonstrations shorter than the horizon enter at step T - L: checked against the dense pass."""
    rng = np.random.default_rng(7)
    passable, goals = random_grid(rng, 4, 4, goal_prob=0.15)
    mdp = GridMDP(torch.from_numpy(passable), 8, goals=torch.from_numpy(goals))
    dense = dense_grid(passable, 8, goals=goals)
    start0 = np.zeros(16)
    start0[np.flatnonzero(passable)[0]] = 0.5
    later = np.zeros(16)
    later[np.flatnonzero(passable)[-1]] = 0.25
    _compare(mdp, dense, rng.normal(size=(4, 4)), 6, None, start0, method, start_by_time={2: later, 5: later})


@pytest.mark.parametrize("family", FAMILIES)
def test_benchmark_map_families_match_dense_reference(family):
    """The maps scripts/bench_planner.py times (open + uniform start, 8% obstacles + centre start,
    reward scale 3 + corner start), small: both recursions agree with the dense reference."""
    n = 8
    passable, reward, start = benchmark_maps(family, n, 1, seed=3, dtype=torch.float64)
    mdp = GridMDP(passable, 8, invalid="stay")
    dense = dense_grid(passable[0].numpy(), 8, "stay")
    for method in ("log", "partition"):
        plan = _compare(mdp, dense, reward[0].numpy(), 2 * n, None, start[0].numpy().reshape(-1), method)
        assert plan.method == method
