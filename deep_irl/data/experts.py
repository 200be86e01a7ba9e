"""Expert demonstrations for the synthetic worlds: the optimal (greedy) policy, rolled out with slip.

The expert of ObjectWorld and BinaryWorld plans with hard discounted value iteration under the
true reward (:func:`deep_irl.planning.value_iteration`) and acts greedily; the world then executes
the chosen action or, with probability ``slip``, an action drawn uniformly among the actions
available in the cell (:meth:`GridMDP.successors_at` gives the next states and their
probabilities, which are sampled here). The demonstrations record the *chosen* actions, one per
state (the last state's too), which is what a learner that models the expert's policy needs.

Rollouts are vectorised across demonstrations (the only Python loop is over time steps) and are
reproducible from a :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.data.grid import GridDataset
from deep_irl.mdp import GridMDP
from deep_irl.planning import value_iteration

#: Dynamics of the classic synthetic worlds (Levine et al. 2011): stay + 4 moves, a move off the map
#: leaves the agent in place, 30% of the time a uniformly random available action is executed.
WORLD_CONNECTIVITY = 4
WORLD_INVALID = "stay"
WORLD_SLIP = 0.3
WORLD_GAMMA = 0.9
EXPERT = "greedy policy of discounted hard value iteration under true_reward, rolled out with slip"


@dataclass(frozen=True)
class ExpertWorld:
    """The size of a synthetic world (ObjectWorld, BinaryWorld) and how its expert demonstrates:
    ``n_maps`` square maps of ``size`` cells, ``demos_per_map`` demonstrations of
    ``demo_length`` states each, the world's ``slip`` and discount, all drawn from ``seed``."""

    n_maps: int = 16
    size: int = 32
    demos_per_map: int = 128
    demo_length: int = 8
    seed: int = 0
    slip: float = WORLD_SLIP
    gamma: float = WORLD_GAMMA

    def meta(self, generator: str, reference: str, **parameters) -> dict:
        """The provenance a world's dataset records (``parameters``: the world's own, e.g. p_blue)."""
        sizes = {"n_maps": self.n_maps, "size": self.size, "demos_per_map": self.demos_per_map}
        return {
            "generator": generator,
            "reference": reference,
            "seed": int(self.seed),
            "gamma": float(self.gamma),
            "parameters": {**sizes, "demo_length": self.demo_length, "slip": self.slip, **parameters},
            "expert": EXPERT,
        }


def greedy_policy(mdp: GridMDP, reward: torch.Tensor | np.ndarray, gamma: float) -> torch.Tensor:
    """The optimal greedy action (B, H, W) under a state reward (B, H, W), discounted by ``gamma``.

    Ties go to the lower action index (*stay* first), as in :class:`~deep_irl.planning.HardPlan`.
    """
    r = torch.as_tensor(np.asarray(reward), dtype=torch.float64, device=mdp.device)
    if r.ndim == 2:
        r = r.unsqueeze(0)
    return value_iteration(mdp, r, gamma=gamma).greedy


def sample_starts(passable: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` flat start states drawn uniformly (with replacement) from the passable cells of one map."""
    cells = np.flatnonzero(np.asarray(passable, dtype=bool).reshape(-1))
    if cells.size == 0:
        raise ValueError("sample_starts: the map has no passable cell")
    return cells[rng.integers(0, cells.size, size=n)]


def rollout(
    mdp: GridMDP,
    greedy: torch.Tensor,
    batch: np.ndarray,
    starts: np.ndarray,
    length: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll out the greedy policy from ``starts`` (flat states) on maps ``batch`` for ``length`` states.

    Returns ``(states, actions, lengths)``: states (K, length) flat indices, actions (K, length)
    the chosen actions (-1 at a terminal state and after it), lengths (K,) the number of states
    up to and including the first terminal state (``length`` when none is reached). States after
    a terminal state repeat it.
    """
    if length < 1:
        raise ValueError(f"rollout: length must be >= 1, got {length}")
    batch = np.asarray(batch, dtype=np.int64)
    starts = np.asarray(starts, dtype=np.int64)
    K = batch.shape[0]
    b_t = torch.as_tensor(batch, device=mdp.device)
    flat_greedy = greedy.reshape(greedy.shape[0], -1)
    flat_term = mdp.terminal.reshape(mdp.batch_size, -1)
    flat_mask = mdp.state_mask.reshape(mdp.batch_size, -1)
    s = torch.as_tensor(starts, device=mdp.device)
    if not bool(flat_mask[b_t, s].all()):
        raise ValueError("rollout: a start state is impassable")
    states = np.empty((K, length), dtype=np.int64)
    actions = np.full((K, length), -1, dtype=np.int64)
    lengths = np.full(K, length, dtype=np.int64)
    done = torch.zeros(K, dtype=torch.bool, device=mdp.device)
    rows = torch.arange(K, device=mdp.device)
    for t in range(length):
        states[:, t] = s.cpu().numpy()
        term = flat_term[b_t, s] & ~done
        lengths[term.cpu().numpy()] = t + 1
        done = done | term
        a = flat_greedy[b_t, s]
        actions[:, t] = torch.where(done, -1, a).cpu().numpy()
        if t == length - 1:
            break
        nxt, prob = mdp.successors_at(b_t, s)  # (K, A, J)
        nxt, prob = nxt[rows, a], prob[rows, a]  # (K, J)
        cum = torch.cumsum(prob, -1)
        u = torch.as_tensor(rng.random(K), dtype=cum.dtype, device=mdp.device) * cum[:, -1]
        j = (cum <= u.unsqueeze(1)).sum(1).clamp(max=nxt.shape[1] - 1)
        s = torch.where(done, s, nxt[rows, j])
    return states, actions, lengths


def demonstrations(
    mdp: GridMDP,
    reward: torch.Tensor | np.ndarray,
    *,
    demos_per_map: int,
    length: int,
    gamma: float,
    rng: np.random.Generator,
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """``demos_per_map`` expert demonstrations of ``length`` states on every map of ``mdp``.

    Starts are uniform over each map's passable cells. Returns ``(cells, actions, traj_map)`` in
    the :class:`~deep_irl.data.GridDataset` layout: cells a list of (L, 2) (row, col) arrays,
    actions a list of (L,) chosen actions, traj_map (K,) map indices (map-major order).
    """
    greedy = greedy_policy(mdp, reward, gamma)
    B = mdp.batch_size
    W = mdp.state_shape[1]
    passable = mdp.state_mask.cpu().numpy()
    batch = np.repeat(np.arange(B), demos_per_map)
    starts = np.concatenate([sample_starts(passable[b], demos_per_map, rng) for b in range(B)])
    states, acts, lengths = rollout(mdp, greedy, batch, starts, length, rng)
    cells = np.stack([states // W, states % W], -1)
    return (
        [cells[k, : lengths[k]] for k in range(len(batch))],
        [acts[k, : lengths[k]] for k in range(len(batch))],
        batch,
    )


def world_mdp(n_maps: int, size: int, slip: float = WORLD_SLIP) -> GridMDP:
    """The dynamics of ObjectWorld / BinaryWorld: ``n_maps`` all-passable ``size`` x ``size`` maps."""
    passable = torch.ones((n_maps, size, size), dtype=torch.bool)
    return GridMDP(passable, connectivity=WORLD_CONNECTIVITY, invalid=WORLD_INVALID, slip=slip)


def expert_dataset(
    features: np.ndarray,
    feature_names: list[str],
    true_reward: np.ndarray,
    world: ExpertWorld,
    rng: np.random.Generator,
    meta: dict,
    feature_units: list[str] | None = None,
) -> GridDataset:
    """A :class:`GridDataset` of all-passable maps (features (N, C, H, W), true reward (N, H, W)) with
    greedy-expert demonstrations rolled out under the world dynamics (:func:`world_mdp`)."""
    n, _, H, W = features.shape
    if H != W:
        raise ValueError(f"expert_dataset: square maps expected, got {H} x {W}")
    slip = world.slip
    mdp = world_mdp(n, H, slip)
    cells, actions, traj_map = demonstrations(
        mdp,
        true_reward,
        demos_per_map=world.demos_per_map,
        length=world.demo_length,
        gamma=world.gamma,
        rng=rng,
    )
    return GridDataset(
        features=[f.astype(np.float32) for f in features],
        passable=[np.ones((H, W), dtype=bool) for _ in range(n)],
        feature_names=list(feature_names),
        trajectories=cells,
        traj_map=traj_map,
        actions=actions,
        true_reward=[r.astype(np.float32) for r in true_reward],
        connectivity=WORLD_CONNECTIVITY,
        invalid=WORLD_INVALID,
        slip=slip,
        feature_units=feature_units,
        meta=meta,
    )
