"""A dataset split as planner tensors on one device, and batches of its maps.

:class:`Problem` holds everything the training loop and the metrics need, built once: the MDP of
all maps (padded), features, demonstrations, expert visitations and start entries, the true
reward when there is one. :meth:`Problem.batch` selects maps without touching the disk.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.data.dataset import GridDataset, LatticeDataset
from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP
from deep_irl.planning import Starts, Trajectories


@dataclass
class Batch:
    """Maps ``index`` of a problem: MDP, features, demos (map index re-numbered 0..B-1)."""

    index: torch.Tensor
    mdp: GridMDP | TabularMDP | StateLatticeMDP
    features: torch.Tensor
    demos: Trajectories
    expert: torch.Tensor
    starts: Starts
    true_reward: torch.Tensor | None
    horizon: int | None
    gamma: float
    reach_goal: bool = False
    # Goal-conditioned demonstrations cut short (reach_goal): ``complete`` (N,) is False for them;
    # ``cut_starts`` enters their weight where each stops. ``expert`` then leaves out the cell each
    # stops at: the objective is the likelihood of the path up to there,
    #   log p = sum_{k < L-1} gamma^k r(s_k) + gamma^(L-1) V(s_{L-1}) - V(s_0),
    # i.e. maxent_loss(starts) - maxent_loss(cut_starts) (docs/reliability.md).
    complete: torch.Tensor | None = None
    cut_starts: Starts | None = None

    @property
    def plan_kwargs(self) -> dict:
        """The planner semantics of this batch (horizon, gamma, reach_goal)."""
        kw: dict = {"horizon": self.horizon, "gamma": self.gamma}
        if self.reach_goal:
            kw["reach_goal"] = True
        return kw

    @property
    def size(self) -> int:
        return int(self.index.numel())


class Problem:
    """A dataset (split) ready for planning.

    Args:
        dataset: a :class:`GridDataset`, :class:`LatticeDataset` or
            :class:`~deep_irl.data.lattice_paths.LatticePathDataset` (kind ``"lattice_paths"``).
        horizon: ``"demos"`` (finite, T = the longest demonstration of each batch; each
            demonstration enters at step T - L), an int T, or None (discounted).
        gamma: the planner's discount (1.0 with a finite horizon unless given).
        horizon_factor: with ``"demos"``, plan each demonstration of L states over
            ceil(factor * L) steps (goal-directed demonstrations may take detours; 1 otherwise).
        reach_goal: model only trajectories that reach a goal within their horizon (the MaxEnt
            distribution over goal-reaching paths; goal-directed datasets).
        align: ``"end"`` (a demonstration of L states is planned as the last L steps: it ends
            at the horizon or a goal) or ``"start"`` (it starts at step 0 and is a prefix of a
            T-step trajectory, e.g. one decision at a lattice's root; needs an int horizon and
            the likelihood objective).
        device: where tensors live.
    """

    def __init__(
        self,
        dataset: GridDataset | LatticeDataset,
        horizon: int | str | None = "demos",
        gamma: float | None = None,
        device: str | torch.device = "cpu",
        horizon_factor: float = 1.0,
        reach_goal: bool = False,
        align: str = "end",
    ) -> None:
        self.dataset = dataset
        self.kind = "grid" if isinstance(dataset, GridDataset) else getattr(dataset, "kind", "lattice")
        # State-action rewards (lattice paths) need expert visitations per action.
        self.per_action = bool(getattr(dataset, "state_action", False))
        self.device = torch.device(device)
        self.horizon_mode = horizon
        if horizon is None and (gamma is None or gamma >= 1.0):
            raise ValueError("discounted planning (horizon: null) needs planner.gamma < 1")
        self.gamma = 1.0 if gamma is None else float(gamma)
        self.horizon_factor = float(horizon_factor)
        self.reach_goal = bool(reach_goal)
        if self.horizon_factor < 1.0:
            raise ValueError(f"planner.horizon_factor must be >= 1, got {horizon_factor}")
        if align not in ("end", "start"):
            raise ValueError(f"planner.align must be 'end' or 'start', got {align!r}")
        if align == "start" and not isinstance(horizon, int):
            raise ValueError("planner.align=start needs an integer planner.horizon")
        self.align = align
        self.mdp = dataset.mdp(device=self.device)
        self.features = dataset.feature_tensor(device=self.device)
        self.demos = dataset.trajectory_tensor(device=self.device)
        if self.kind == "grid":
            self.true_reward = dataset.reward_tensor(device=self.device)
            self.cell_size = np.asarray(dataset.cell_size, dtype=np.float64)
        else:
            tr = getattr(dataset, "true_reward", None)
            self.true_reward = None if tr is None else torch.from_numpy(tr.astype(np.float32)).to(self.device)
            self.cell_size = np.asarray(
                getattr(dataset, "cell_size", np.ones(dataset.n_maps)), dtype=np.float64
            )
        self.n_maps = dataset.n_maps
        if isinstance(horizon, int) and self.demos.max_length > horizon:
            raise ValueError(
                f"a demonstration has {self.demos.max_length} states, more than horizon {horizon}"
            )
        # Demonstrations cut short before their goal matter to the goal-conditioned model only.
        self.cut = self.steps_left = None
        if self.reach_goal and self.kind == "grid":
            no_goal = sorted(
                {int(m) for m in dataset.traj_map if not dataset.goals or not dataset.goals[int(m)].any()}
            )
            if no_goal:
                raise ValueError(
                    f"{dataset.source}: planner.reach_goal=true but map {no_goal[0]} (of {len(no_goal)}) has "
                    "demonstrations and no goal cell; give every map a goal or set planner.reach_goal=false"
                )
            cut = dataset.incomplete()
            if cut.any():
                self.cut = torch.from_numpy(cut).to(self.device)
                self.steps_left = torch.from_numpy(dataset.steps_left()).to(self.device)
                if isinstance(horizon, int):
                    need = self.demos.lengths + self.steps_left
                    if bool((need > horizon).any()):
                        j = int((need > horizon).nonzero()[0])
                        raise ValueError(
                            f"{dataset.source}: trajectory {j} stops {int(self.steps_left[j])} moves before its "
                            f"goal and needs a horizon of {int(need[j])} states, more than planner.horizon={horizon}"
                        )

    @property
    def n_channels(self) -> int:
        return self.features.shape[1]

    @property
    def feature_names(self) -> list[str]:
        return list(self.dataset.feature_names)

    def batch_horizon(self, demos: Trajectories) -> int | None:
        if self.horizon_mode is None:
            return None
        if self.horizon_mode == "demos":
            return int(demos.planned_steps.max())
        return int(self.horizon_mode)

    def batch(self, index: Sequence[int] | torch.Tensor | None = None) -> Batch:
        """The maps ``index`` (all when None) with their demonstrations and statistics."""
        if index is None:
            idx = torch.arange(self.n_maps, device=self.device)
        else:
            idx = torch.as_tensor(index, dtype=torch.long, device=self.device)
        mdp = self.mdp if index is None else self.mdp.select(idx)
        remap = torch.full((self.n_maps,), -1, dtype=torch.long, device=self.device)
        remap[idx] = torch.arange(idx.numel(), device=self.device)
        keep = remap[self.demos.batch] >= 0
        lengths = self.demos.lengths[keep]
        cut = None if self.cut is None else self.cut[keep]
        if cut is not None and not bool(cut.any()):
            cut = None
        # A demonstration cut short is planned as long as it would have been had it gone on by
        # the fewest moves to its goal (L + steps left), so that the goal is in reach.
        planned = lengths if cut is None else lengths + self.steps_left[keep]
        horizons = None
        if self.align == "start":
            horizons = torch.full_like(lengths, int(self.horizon_mode))
        elif self.horizon_mode == "demos" and (self.horizon_factor != 1.0 or cut is not None):
            horizons = torch.ceil(planned.double() * self.horizon_factor).long()
        elif cut is not None:
            horizons = planned
        actions = None if self.demos.actions is None else self.demos.actions[keep]
        if cut is not None and actions is not None:
            # The path ends where it stops: an action recorded at that cell is not part of it.
            actions = actions.clone()
            n = torch.nonzero(cut).squeeze(1)
            actions[n, lengths[n] - 1] = -1
        demos = Trajectories(
            remap[self.demos.batch[keep]], self.demos.states[keep], lengths, actions, horizons
        )
        if len(demos) == 0:
            raise ValueError(f"maps {idx.tolist()} hold no demonstrations")
        horizon = self.batch_horizon(demos)
        starts = demos.starts(mdp, horizon)
        complete = cut_starts = None
        if cut is None:
            expert = demos.visitation(
                mdp, gamma=self.gamma, per_action=self.per_action, dtype=self.features.dtype
            )
        else:
            # Expert counts up to the cell before each cut; the cut cell's reward is in V there.
            prefix = Trajectories(demos.batch, demos.states, lengths - cut.long(), None, horizons)
            expert = prefix.visitation(
                mdp, gamma=self.gamma, per_action=self.per_action, dtype=self.features.dtype
            )
            last = lengths[cut] - 1
            n = torch.nonzero(cut).squeeze(1)
            cut_starts = Starts(
                demos.batch[n],
                demos.states[n, last],
                starts.weight[n] * self.gamma ** last.double(),
                starts.time[n] + last,
            )
            complete = ~cut
        true_reward = None if self.true_reward is None else self.true_reward[idx]
        return Batch(
            idx,
            mdp,
            self.features[idx],
            demos,
            expert,
            starts,
            true_reward,
            horizon,
            self.gamma,
            self.reach_goal,
            complete,
            cut_starts,
        )

    def map_batches(self, batch_size: int) -> list[torch.Tensor]:
        """All maps in order, in chunks of ``batch_size`` (for evaluation)."""
        return list(torch.arange(self.n_maps, device=self.device).split(batch_size))
