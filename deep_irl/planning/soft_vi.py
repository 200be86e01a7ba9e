"""Soft (MaxEnt) value iteration: the validating dispatcher over the two recursions.

    Q_t(s, a) = r(s, a) + gamma * E[V_{t+1}(s') | s, a]
    V_t(s)    = log sum_{a available} exp Q_t(s, a)          (non-terminal s)
    V_t(g)    = r(g)                                           (terminal g: arrival reward, no action)
    pi_t(a|s) = exp(Q_t(s, a) - V_t(s))

Finite horizon T: V_T = 0, trajectories hold T states s_0..s_{T-1}, the policy is non-stationary
and ``values`` is (T + 1, B, *state). Discounted: the fixed point V = T(V), ``values`` is
(B, *state). A state reward is collected at every visited state, the start included; a
state-action reward r(s, a) when a is taken in s (so never in a terminal state).

:func:`soft_value_iteration` checks its inputs once and picks the recursion: the partition form
(:mod:`deep_irl.planning.partition`, deterministic finite-horizon MDPs with gamma = 1, without an
autograd graph; on grids only for state rewards) or log space (:mod:`deep_irl.planning.log_space`, always right); maps the partition form
cannot hold in float range are replanned alone and recorded in the plan's ``fallback``.
"""

from __future__ import annotations

from typing import Literal

import torch

from deep_irl.planning import partition
from deep_irl.planning.bellman import (  # noqa: F401  (re-exported: the names callers know)
    MDPLike,
    normalize_reward,
    q_values,
    soft_backup,
    terminal_reward,
)
from deep_irl.planning.checks import check_reward
from deep_irl.planning.fixed_point import ConvergenceWarning, check_horizon_gamma  # noqa: F401
from deep_irl.planning.log_space import LogPlan, plan_discounted, plan_finite, uses_grid_kernels  # noqa: F401
from deep_irl.planning.plan import Fallback, SoftPlan
from deep_irl.planning.starts import Probes

Method = Literal["auto", "log", "partition"]


def soft_value_iteration(
    mdp: MDPLike,
    reward: torch.Tensor,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    tol: float = 1e-8,
    max_iter: int = 100_000,
    method: Method = "auto",
    compile: bool | str = False,
    reach_goal: bool = False,
    memory_gb: float | None = None,
    probes: Probes | None = None,
) -> SoftPlan:
    """Soft value iteration; returns a :class:`~deep_irl.planning.plan.SoftPlan`.

    Args:
        mdp: a :class:`~deep_irl.mdp.GridMDP`, :class:`~deep_irl.mdp.TabularMDP` or
            :class:`~deep_irl.mdp.StateLatticeMDP`.
        reward: (B, *state) state reward or (B, A, *state) state-action reward.
        horizon: number of states per trajectory T (finite horizon); None for discounted.
        gamma: discount; default 1.0 with a horizon, required (< 1) without.
        tol, max_iter: discounted stopping rule on the sup-norm change of V (never below the
            dtype's resolution, :mod:`deep_irl.planning.fixed_point`). A warning
            (:class:`ConvergenceWarning`) says when ``max_iter`` ran out first.
        method: ``"log"`` (log space, differentiable by autograd), ``"partition"`` (the
            rescaled partition-function form; deterministic finite-horizon MDPs with gamma = 1,
            state rewards on grids, any reward on lattices; maps out of float range replanned alone) or ``"auto"`` (partition when it
            applies and no gradient is being recorded, else log).
        compile: ``True``: the fused step kernels through ``torch.compile`` (one warm-up per
            process: dynamic shapes, no recompilation per map); ``"auto"``: compiled where a
            step has at least :data:`~deep_irl.planning.compiled.AUTO_MIN_CELLS` cells over the
            batch, eager below; ``False``: eager (:mod:`deep_irl.planning.compiled`).
        reach_goal: finite horizon only: trajectories must reach a terminal state by step T - 1
            (V_T = -inf instead of 0), i.e. the MaxEnt distribution over goal-reaching paths of
            goal-directed navigation (Ziebart et al. 2008). Needs terminal states.
        memory_gb: finite horizon: the budget for the recursion's kept slices; beyond it the plan
            keeps checkpoints and recomputes segments in its forward pass
            (:mod:`deep_irl.planning.checkpoints`; None: keep every slice).
        probes: finite horizon: points (map, state, step) whose V_t the backward pass records,
            as ``plan.probed`` (float64), whatever the plan keeps.

    Raises :class:`~deep_irl.planning.checks.RewardError` for a NaN/inf reward on a state the
    planner uses (:mod:`deep_irl.planning.checks`).
    """
    reward = normalize_reward(mdp, reward)
    check_reward(mdp, reward)
    horizon, gamma = check_horizon_gamma(horizon, gamma)
    if method not in ("auto", "log", "partition"):
        raise ValueError(f"method must be 'auto', 'log' or 'partition', got {method!r}")
    if reach_goal:
        if horizon is None:
            raise ValueError("reach_goal needs a finite horizon")
        if not bool(mdp.terminal.any()):
            raise ValueError("reach_goal needs terminal (goal) states in the MDP")
        if method == "partition":
            raise ValueError(
                "method='partition' does not apply with reach_goal (Z is 0 off the goals' reach)"
            )
        method = "log"
    if mdp.batch_size == 0:
        return _empty_plan(mdp, reward, horizon, gamma, compile, reach_goal)

    if method != "log":
        ok, why = partition.applicable(mdp, reward, horizon, gamma)
        if method == "partition" and not ok:
            raise ValueError(f"method='partition' does not apply here: {why}")
        if ok and not (torch.is_grad_enabled() and reward.requires_grad):
            plan, in_range = partition.plan(
                mdp, reward, horizon, compile=compile, memory_gb=memory_gb, probes=probes
            )
            if plan is not None:
                if not bool(in_range.all()):
                    failed = (~in_range).nonzero().squeeze(1)
                    plan.fallback = _replan(mdp, reward, horizon, failed, compile, memory_gb, probes)
                    if probes is not None:
                        sub_probes, where = probes.select(failed, mdp.batch_size)
                        if len(sub_probes):
                            plan.probed[where] = plan.fallback.plan.probed
                return plan
            # No map in range: the log-space recursion below is always right.

    if horizon is None:
        if probes is not None:
            raise ValueError("probes need a finite horizon")
        return plan_discounted(mdp, reward, gamma, tol=tol, max_iter=max_iter, compile=compile)
    return plan_finite(
        mdp,
        reward,
        horizon,
        gamma,
        compile=compile,
        reach_goal=reach_goal,
        memory_gb=memory_gb,
        probes=probes,
    )


def _empty_plan(
    mdp: MDPLike, reward: torch.Tensor, horizon: int | None, gamma: float, compile: bool, reach_goal: bool
) -> LogPlan:
    """The plan of a batch of no maps: empty values (the recursions reduce per map, which needs one)."""
    if horizon is None:
        return LogPlan(mdp, reward, None, gamma, 0, values=reward.new_zeros((0, *mdp.state_shape)))
    return LogPlan(
        mdp,
        reward,
        horizon,
        gamma,
        horizon,
        centred=reward.new_zeros((horizon + 1, 0, *mdp.state_shape)),
        offset=torch.zeros(horizon + 1, 0, dtype=torch.float64, device=reward.device),
        compile=compile,
        reach_goal=reach_goal,
    )


def _replan(
    mdp: MDPLike,
    reward: torch.Tensor,
    horizon: int,
    failed: torch.Tensor,
    compile: bool,
    memory_gb: float | None = None,
    probes: Probes | None = None,
) -> Fallback:
    """Replan the maps ``failed`` alone: in float64 partition form when that covers them (range
    e^-700 instead of e^-70) and they are few (it stores twice the bytes per map), else in log
    space."""
    sub_mdp = mdp.select(failed)
    sub_probes = None if probes is None else probes.select(failed, mdp.batch_size)[0]
    if reward.dtype == torch.float32 and 4 * failed.numel() <= mdp.batch_size:
        sub, sub_ok = partition.plan(
            sub_mdp, reward[failed].double(), horizon, compile=compile, memory_gb=memory_gb, probes=sub_probes
        )
        if sub is not None and bool(sub_ok.all()):
            return Fallback(failed, sub)
    sub = plan_finite(
        sub_mdp, reward[failed], horizon, 1.0, compile=compile, memory_gb=memory_gb, probes=sub_probes
    )
    return Fallback(failed, sub)
