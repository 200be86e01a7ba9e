"""Hard (max) value iteration and exact policy evaluation, on the same transition operators.

Used for experts (demonstrations from the optimal policy under a true reward) and for the
expected value difference metric. Same semantics as the soft planner (docs/mdp.md): a state
reward is collected at every visited state, terminal states collect their reward on arrival.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from deep_irl.planning.bellman import MDPLike, hard_backup, normalize_reward, terminal_reward
from deep_irl.planning.checkpoints import DEFAULT_MEMORY_GB, checkpoint_stride, checkpoint_times, segments
from deep_irl.planning.fixed_point import check_horizon_gamma, fixed_point


@dataclass
class HardPlan:
    """Optimal values and greedy policy.

    Attributes:
        values: (T + 1, B, *state) for a finite horizon, else (B, *state).
        greedy: long (T, B, *state) or (B, *state): the first maximising action (ties broken
            towards the lower action index, so *stay* wins ties).
    """

    values: torch.Tensor
    greedy: torch.Tensor
    horizon: int | None
    gamma: float
    iterations: int
    residual: float

    def policy(self, n_actions: int, t: int | None = None) -> torch.Tensor:
        """The greedy policy as one-hot probabilities (B, A, *state)."""
        a = self.greedy if self.horizon is None else self.greedy[t]
        return torch.nn.functional.one_hot(a, n_actions).movedim(-1, 1).to(self.values.dtype)


def value_iteration(
    mdp: MDPLike,
    reward: torch.Tensor,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    reach_goal: bool = False,
) -> HardPlan:
    """V(s) = max_a [r(s, a) + gamma E V(s')]: finite horizon (V_T = 0, or -inf with
    ``reach_goal``: the best path that reaches a terminal state by step T - 1) or the discounted
    fixed point."""
    reward = normalize_reward(mdp, reward)
    horizon, gamma = check_horizon_gamma(horizon, gamma)
    B = reward.shape[0]
    v = reward.new_zeros((B, *mdp.state_shape))
    if reach_goal:
        if horizon is None or not bool(mdp.terminal.any()):
            raise ValueError("reach_goal needs a finite horizon and terminal states")
        v = torch.full_like(v, float("-inf"))
    if horizon is not None:
        vs, args = [v], []
        for _ in range(horizon):
            v, a = hard_backup(mdp, reward, v, gamma)
            vs.append(v)
            args.append(a)
        return HardPlan(torch.stack(vs[::-1]), torch.stack(args[::-1]), horizon, gamma, horizon, 0.0)
    v, it, residual, _ = fixed_point(
        lambda x: hard_backup(mdp, reward, x, gamma)[0],
        v,
        tol=tol,
        max_iter=max_iter,
        what="value iteration",
        gamma=gamma,
    )
    _, a = hard_backup(mdp, reward, v, gamma)
    return HardPlan(v, a, None, gamma, it, residual)


@torch.no_grad()
def greedy_paths(
    mdp: MDPLike,
    reward: torch.Tensor,
    batch: torch.Tensor,
    starts: torch.Tensor,
    steps: torch.Tensor,
    *,
    gamma: float | None = None,
    reach_goal: bool = False,
    memory_gb: float | None = DEFAULT_MEMORY_GB,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Greedy rollouts of the finite-horizon hard plan (:func:`value_iteration`), within a memory
    budget: what the paths a learned reward plans are made of.

    Rollout i starts in flat state ``starts[i]`` of map ``batch[i]`` with ``steps[i]`` steps to go
    (it enters the plan of T = max(steps) steps at step T - steps[i]) and takes the first
    maximising action until it reaches a terminal state or its steps run out. Deterministic MDPs.

    The plan is never stored whole: the greedy actions of one segment of steps are kept (one byte
    per state and step) and recomputed from value checkpoints every k steps when T steps would
    not fit ``memory_gb`` (:func:`~deep_irl.planning.checkpoints.checkpoint_stride`; None: one
    segment): about 2 sqrt(8 T) bytes per state, 0.36 GB for 10^6 states at T = 4096, where the
    stored plan of :func:`value_iteration` keeps 16 bytes per state and step (65 GB); one more
    backward pass of time.

    Returns ``(positions, reached)``: long (n, T + 1), the state of rollout i at step t (its start
    until it enters, then where it is), and bool (n,): it ended in a terminal state, its value on
    entry finite (with ``reach_goal``: a terminal state could be reached in its steps).
    """
    if not getattr(mdp, "deterministic", False):
        raise ValueError("greedy_paths needs a deterministic MDP")
    reward = normalize_reward(mdp, reward)
    steps = torch.as_tensor(steps, device=mdp.device).long()
    if steps.numel() and int(steps.min()) < 1:
        raise ValueError("greedy_paths: every rollout needs steps >= 1")
    T = int(steps.max()) if steps.numel() else 1
    gamma = 1.0 if gamma is None else float(gamma)
    B, S, n = reward.shape[0], mdp.n_states, len(starts)
    if mdp.n_actions > 127:
        raise ValueError(f"greedy_paths keeps actions as int8: {mdp.n_actions} actions are too many")
    entry = T - steps
    batch = torch.as_tensor(batch, device=mdp.device).long()
    s = torch.as_tensor(starts, device=mdp.device).long().clone()
    term = mdp.terminal.reshape(B, S)
    v0 = reward.new_full((B, *mdp.state_shape), float("-inf") if reach_goal else 0.0)
    if reach_goal and not bool(mdp.terminal.any()):
        raise ValueError("reach_goal needs terminal states")
    stride = checkpoint_stride(T, step_bytes=B * S, checkpoint_bytes=8.0 * B * S, memory_gb=memory_gb)
    kept = {T: v0}
    if stride is not None:  # one backward pass for the checkpoints
        times, v = set(checkpoint_times(T, stride)), v0
        for t in range(T - 1, 0, -1):
            v = hard_backup(mdp, reward, v, gamma)[0]
            if t in times:
                kept[t] = v
    positions = s.new_empty((n, T + 1))
    positions[:, 0] = s
    feasible = torch.zeros(n, dtype=torch.bool, device=mdp.device)
    done = term[batch, s].clone()
    for t0, t1 in segments(T, stride):
        v = kept.pop(t1)
        greedy = torch.empty((t1 - t0, B, S), dtype=torch.int8, device=mdp.device)
        for t in range(t1 - 1, t0 - 1, -1):
            v, a = hard_backup(mdp, reward, v, gamma)
            greedy[t - t0] = a.reshape(B, S)
            entering = entry == t
            if bool(entering.any()):
                feasible[entering] = torch.isfinite(v.reshape(B, S)[batch[entering], s[entering]])
        for t in range(t0, t1):
            moving = (entry <= t) & feasible & ~done
            if bool(moving.any()):
                bm, sm = batch[moving], s[moving]
                a = greedy[t - t0][bm, sm].long()
                nxt = mdp.successors_at(bm, sm)[0][..., 0]  # (m, A): deterministic targets
                s[moving] = nxt.gather(1, a.unsqueeze(1)).squeeze(1)
                done[moving] = term[bm, s[moving]]
            positions[:, t + 1] = s
        del greedy
    return positions, feasible & term[batch, s]


def policy_evaluation(
    mdp: MDPLike,
    reward: torch.Tensor,
    policy: torch.Tensor,
    *,
    gamma: float,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> torch.Tensor:
    """V^pi for a stationary policy (B, A, *state) under the discounted reward: (B, *state)."""
    reward = normalize_reward(mdp, reward)
    sa = reward.ndim == len(mdp.state_shape) + 2
    r_pi = (policy * reward).sum(1) if sa else reward
    v = torch.zeros_like(r_pi)
    live = mdp.state_mask & ~mdp.terminal
    r_term = terminal_reward(mdp, reward)
    for _ in range(max_iter):
        new = r_pi + gamma * (policy * mdp.expect(v)).sum(1)
        new = torch.where(mdp.terminal, r_term, new).masked_fill(~mdp.state_mask, 0.0)
        done = float((new - v).abs().max()) <= tol
        v = new
        if done:
            break
    return torch.where(live | mdp.terminal, v, torch.zeros_like(v))
