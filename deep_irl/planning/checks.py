"""Input checks at the planner's entry: a reward the recursion would turn into NaN is refused.

One rule, in one place: every reward the planner *uses* must be finite. A state reward is used
on every state (passable cell / lattice node), a state-action reward r(s, a) on every action
that can be chosen in a non-terminal state. Entries the planner never reads (impassable cells,
padding, unavailable actions) may hold anything: :func:`~deep_irl.planning.soft_vi.normalize_reward`
zeroes them, so marking a cell impassable is *the* way to forbid it (not a -inf reward).
A map with no state at all has nothing to plan and is refused too.
"""

from __future__ import annotations

import torch


class RewardError(ValueError):
    """A reward given to the planner is not finite where the planner uses it."""


def check_reward(mdp, reward: torch.Tensor) -> None:
    """Raise :class:`RewardError` for a map without states or a non-finite used reward entry.

    ``reward`` is (B, *state) or (B, A, *state), already shaped by ``normalize_reward``.
    """
    B = mdp.batch_size
    if B == 0:
        return  # no map: nothing to check (the planner returns an empty plan)
    has_state = mdp.state_mask.reshape(B, -1).any(1)
    if not bool(has_state.all()):
        b = int((~has_state).nonzero()[0])
        raise RewardError(
            f"map {b} of the batch has no passable cell (all obstacles): there is nothing to plan; "
            "drop the map or fix its passable mask"
        )
    with torch.no_grad():
        if bool(torch.isfinite(reward.sum())):
            return  # every entry is finite (one pass; a NaN or inf anywhere makes the sum non-finite)
    state_reward = reward.ndim == len(mdp.state_shape) + 1
    if state_reward:
        used = mdp.state_mask
    else:
        live = mdp.state_mask & ~mdp.terminal
        used = mdp.available & live.unsqueeze(1)
    bad = ~torch.isfinite(reward) & used
    if not bool(bad.any()):
        return
    where = [int(i) for i in bad.nonzero()[0]]
    value = float(reward[tuple(where)])
    n = int(bad.sum())
    if state_reward:
        item = f"map {where[0]}, state {tuple(where[1:])}"
    else:
        item = f"map {where[0]}, action {where[1]}, state {tuple(where[2:])}"
    raise RewardError(
        f"soft_value_iteration: the reward is {value} at {item} ({n} non-finite entries in all); "
        "rewards must be finite on every passable state (a diverged reward network gives NaN). "
        "To forbid a cell, mark it impassable instead of giving it a -inf reward."
    )


class UnreachableGoalError(ValueError):
    """Goal-conditioned planning (``reach_goal``) from a start that reaches no goal in time.

    ``settings``: the arguments its fix names (the goal rule and the horizon)."""

    settings = ("reach_goal", "horizon")


def check_goals_reachable(
    plan, batch: torch.Tensor, state: torch.Tensor, time: torch.Tensor, what: str
) -> None:
    """Raise :class:`UnreachableGoalError` for the first start entry (map ``batch``, flat
    ``state``, step ``time``) where the finite-horizon ``plan``'s V is -inf.

    Under ``reach_goal`` V_t(s) = -inf says that no path of the remaining T - t states from s ends
    at a goal: the start is walled off from every goal, or the goal is farther than the horizon.
    The planner cannot tell this from the reward (it is the map's doing), so the objectives call
    this where they read V at the starts, instead of returning a loss of -inf.
    """
    if plan.horizon is None or batch.numel() == 0:
        return
    with torch.no_grad():
        v = plan.values.reshape(plan.horizon + 1, plan.mdp.batch_size, -1)[time, batch, state]
        bad = torch.isneginf(v)
        if not bool(bad.any()):
            return
        i = int(bad.nonzero()[0])
    b, t = int(batch[i]), int(time[i])
    cell = tuple(int(c) for c in torch.unravel_index(state[i].cpu(), plan.mdp.state_shape))
    raise UnreachableGoalError(
        f"reach_goal: the goal is unreachable from map {b}'s start {cell} ({what} {i}; "
        f"{int(bad.sum())} such start(s) in all): no path of at most {plan.horizon - t} states from "
        "there ends at a goal of the map. The start is walled off from every goal, or the goal is "
        "farther than the horizon allows: connect the start to a goal (its passable mask), drop "
        "that start, raise horizon, or plan without reach_goal."
    )
