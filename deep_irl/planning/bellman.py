"""The Bellman backups shared by soft and hard value iteration, and the reward conventions.

    Q(s, a) = r(s, a) + gamma * E[V'(s') | s, a]          (-inf where a cannot be chosen)
    soft:  V(s) = log sum_a exp Q(s, a)      hard:  V(s) = max_a Q(s, a)
    V(g)   = r(g)  for a terminal state g (arrival reward; 0 for a state-action reward)

Impassable states hold 0. A reward is (B, *state) (state reward, collected at every visited state)
or (B, A, *state) (state-action reward, collected when a is taken in s).
"""

from __future__ import annotations

import torch

from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP

MDPLike = GridMDP | TabularMDP | StateLatticeMDP


def is_state_reward(mdp: MDPLike, reward: torch.Tensor) -> bool:
    """True for a (B, *state) state reward, False for a (B, A, *state) state-action reward."""
    return reward.ndim == len(mdp.state_shape) + 1


def normalize_reward(mdp: MDPLike, reward: torch.Tensor) -> torch.Tensor:
    """Check a reward's shape against the MDP; add the batch dimension to an unbatched state reward."""
    reward = torch.as_tensor(reward)
    if not reward.is_floating_point():
        raise TypeError(f"reward must be a floating-point tensor, got {reward.dtype}")
    S = mdp.state_shape
    B, A = mdp.batch_size, mdp.n_actions
    if reward.shape == S and B == 1:
        reward = reward.unsqueeze(0)
    if reward.shape not in ((B, *S), (B, A, *S)):
        raise ValueError(
            f"reward must be (B, *state) = {(B, *S)} or (B, A, *state) = {(B, A, *S)}; "
            f"got {tuple(reward.shape)}"
        )
    if reward.device != mdp.device:
        raise ValueError(f"reward is on {reward.device} but the MDP is on {mdp.device}")
    mask = mdp.state_mask if reward.ndim == len(S) + 1 else mdp.state_mask.unsqueeze(1)
    # Rewards outside the map (padding, walls) never count; zero them so that NaN or inf there
    # cannot reach the recursion or its gradient.
    return reward.masked_fill(~mask, 0.0)


def terminal_reward(mdp: MDPLike, reward: torch.Tensor) -> torch.Tensor:
    """What a terminal state collects on arrival: its state reward (0 for state-action rewards)."""
    if is_state_reward(mdp, reward):
        return reward
    return torch.zeros_like(reward[:, 0])


def q_values(mdp: MDPLike, reward: torch.Tensor, next_values: torch.Tensor, gamma: float) -> torch.Tensor:
    """Q(s, a) = r(s, a) + gamma E[V'(s')] as (B, A, *state); -inf where a cannot be chosen."""
    ev = mdp.expect(next_values)
    if gamma != 1.0:
        ev = gamma * ev
    r = reward.unsqueeze(1) if is_state_reward(mdp, reward) else reward
    return (ev + r).masked_fill(~mdp.choice_mask, float("-inf"))


def _finish(mdp: MDPLike, reward: torch.Tensor, v: torch.Tensor, terminal_shift) -> torch.Tensor:
    v = torch.where(mdp.terminal, terminal_reward(mdp, reward) - terminal_shift, v)
    return v.masked_fill(~mdp.state_mask, 0.0)


def soft_backup(
    mdp: MDPLike,
    reward: torch.Tensor,
    next_values: torch.Tensor,
    gamma: float,
    terminal_shift: torch.Tensor | float = 0.0,
) -> torch.Tensor:
    """One soft Bellman backup V = T(V'): (B, *state) -> (B, *state).

    ``terminal_shift`` is subtracted from terminal values (used when V' is centred, V' = V - c,
    so that T(V') = T(V) - gamma * c holds at terminal states too).
    """
    if is_state_reward(mdp, reward):
        # State reward: log sum_a exp(r + x_a) = r + log sum_a exp(x_a) saves an (A, S) add.
        ev = mdp.expect(next_values)
        if gamma != 1.0:
            ev = gamma * ev
        v = reward + torch.logsumexp(ev.masked_fill(~mdp.choice_mask, float("-inf")), 1)
    else:
        v = torch.logsumexp(q_values(mdp, reward, next_values, gamma), 1)
    return _finish(mdp, reward, v, terminal_shift)


def hard_backup(
    mdp: MDPLike, reward: torch.Tensor, next_values: torch.Tensor, gamma: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """One hard backup: (V, greedy action) with V = max_a Q (ties: the lowest action index)."""
    best, arg = q_values(mdp, reward, next_values, gamma).max(1)
    return _finish(mdp, reward, best, 0.0), arg
