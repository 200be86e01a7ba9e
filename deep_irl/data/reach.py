"""Fewest moves from every cell to a goal, by the MDP's own move rule (``GridMDP.valid``).

Goal-conditioned planning (``planner.reach_goal``) gives a path probability only to paths that
reach a goal in time, so a demonstration cut short needs to know how far its goal still is:
its planned horizon must leave room for the rest of the way, and a demonstration whose goal
cannot be reached at all (walled off) is refused when the dataset is loaded.

    d_0(s) = 0 on goals, "far" elsewhere;   d_{k+1}(s) = min(d_k(s), 1 + min_{valid a} d_k(s + move_a))

iterated to its fixed point (as many sweeps as the longest shortest path), batched over maps.
"""

from __future__ import annotations

import torch

from deep_irl.mdp import GridMDP


@torch.no_grad()
def steps_to_goal(mdp: GridMDP) -> torch.Tensor:
    """(B, H, W) long: the fewest moves from each passable cell to a goal (terminal) cell of its
    map; -1 where no goal can be reached (and on impassable cells)."""
    far = float(mdp.n_states + 1)
    d = torch.full(mdp.state_mask.shape, far, dtype=torch.float64, device=mdp.device)
    d = d.masked_fill(mdp.terminal, 0.0)
    for _ in range(mdp.n_states + 1):
        nxt = mdp.next_values(d).masked_fill(~mdp.valid, far)  # (B, A, H, W): d of each move's target
        new = torch.minimum(d, 1.0 + nxt.amin(1)).masked_fill(mdp.terminal, 0.0)
        new = new.masked_fill(~mdp.state_mask, far)
        if torch.equal(new, d):
            break
        d = new
    return torch.where(d >= far, -1, d.long())
