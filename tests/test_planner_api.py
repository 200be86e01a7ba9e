"""The planner's shape: plan types, the expected_visitation signatures, caches beside the MDP,
the dtype-aware stopping rule, and NaN-free likelihood gradients."""

import warnings

import pytest
import torch

from deep_irl.mdp import GridMDP
from deep_irl.planning import (
    SoftPlan,
    Trajectories,
    demo_log_likelihood,
    expected_visitation,
    soft_value_iteration,
    value_iteration,
)
from deep_irl.planning.log_space import LogPlan
from deep_irl.planning.partition import PartitionPlan


def _open(n=6, b=1):
    return GridMDP(torch.ones(b, n, n, dtype=torch.bool), 8)


def test_each_recursion_returns_its_plan_type():
    mdp = _open()
    R = -torch.rand(1, 6, 6, dtype=torch.float64)
    fast = soft_value_iteration(mdp, R, horizon=5, method="partition")
    log = soft_value_iteration(mdp, R, horizon=5, method="log")
    disc = soft_value_iteration(mdp, R, gamma=0.9)
    assert isinstance(fast, PartitionPlan) and fast.fallback is None
    assert isinstance(log, LogPlan) and isinstance(disc, LogPlan)
    assert all(isinstance(p, SoftPlan) for p in (fast, log, disc))
    assert torch.allclose(fast.values, log.values, atol=1e-12)


def test_old_expected_visitation_signature_warns_and_agrees():
    mdp = _open()
    R = -torch.rand(1, 6, 6, dtype=torch.float64)
    plan = soft_value_iteration(mdp, R, horizon=5)
    start = mdp.state_mask.double() / 36
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new = expected_visitation(plan, start)
    with pytest.warns(DeprecationWarning, match="expected_visitation\\(plan, start\\)"):
        old = expected_visitation(mdp, plan, start)
    assert torch.equal(new, old)
    with pytest.raises(ValueError, match="another MDP"), pytest.warns(DeprecationWarning):
        expected_visitation(_open(), plan, start)
    with pytest.raises(TypeError):
        expected_visitation(start, start)


def test_planner_caches_live_beside_the_mdp_not_in_it():
    passable = torch.ones(1, 12, 12, dtype=torch.bool)
    passable[0, 5, :] = (
        False  # two components (walled-off pockets: no longer rescaled apart, the per-cell offsets cover them)
    )
    mdp = GridMDP(passable, 8)
    soft_value_iteration(mdp, -torch.rand(1, 12, 12), horizon=8, method="partition")
    assert "_cache" not in vars(mdp)


@pytest.mark.parametrize("solver", ["soft", "hard"])
def test_float32_stops_at_its_resolution_not_at_max_iter(solver):
    """tol = 1e-12 is below float32's resolution of |V| ~ 30: the stopping rule's floor
    4 eps max|V| ends the iteration (before the floor it ran to max_iter)."""
    mdp = _open(8)
    R = -torch.rand(1, 8, 8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if solver == "soft":
            plan = soft_value_iteration(mdp, R, gamma=0.95, tol=1e-12, max_iter=20_000)
            assert plan.converged
        else:
            plan = value_iteration(mdp, R, gamma=0.95, tol=1e-12, max_iter=20_000)
    assert plan.iterations < 2_000


def test_likelihood_gradient_is_finite_with_actions_at_last_states():
    """Demonstrations of different lengths, each with an action recorded at its last state (and
    one missing action in the middle): the gradient must have no NaN."""
    mdp = _open(5)
    R = (-torch.rand(1, 5, 5, dtype=torch.float64)).requires_grad_(True)
    right = mdp.moves.index((0, 1))
    demos = Trajectories.from_lists(
        [[0, 1, 2, 3], [5, 6], [10, 11, 12]],
        actions=[[right, right, -1, right], [right, right], [right, right, right]],
    )
    ll = demo_log_likelihood(mdp, R, demos, horizon=4)
    assert torch.isfinite(ll).all()
    (g,) = torch.autograd.grad(ll.sum(), R)
    assert torch.isfinite(g).all()
