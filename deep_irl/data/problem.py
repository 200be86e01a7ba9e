"""A dataset split as planner tensors on one device, and batches of its maps.

:class:`Problem` holds everything the training loop and the metrics need, built once: the MDP of
all maps (padded), features, demonstrations, expert visitations and start entries, the true
reward when there is one. :meth:`Problem.batch` selects maps without touching the disk.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from deep_irl.data.archive import DatasetError
from deep_irl.data.base import Dataset
from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP
from deep_irl.planning import PlannerSpec, Starts, Trajectories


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
    horizon: int | None  # T of this batch (planner.horizon "demos": its longest demonstration)
    planner: PlannerSpec
    # Goal-conditioned demonstrations cut short (reach_goal): ``complete`` (N,) is False for them;
    # ``cut_starts`` enters their weight where each stops. ``expert`` then leaves out the cell each
    # stops at: the objective is the likelihood of the path up to there,
    #   log p = sum_{k < L-1} gamma^k r(s_k) + gamma^(L-1) V(s_{L-1}) - V(s_0),
    # i.e. maxent_loss(starts) - maxent_loss(cut_starts) (docs/reliability.md).
    complete: torch.Tensor | None = None
    cut_starts: Starts | None = None

    @property
    def gamma(self) -> float:
        return self.planner.gamma

    def planner_args(self, *, how: bool = True) -> dict:
        """The planner's keyword arguments for this batch (:meth:`PlannerSpec.kwargs`)."""
        return self.planner.kwargs(self.horizon, how=how)

    @property
    def size(self) -> int:
        return int(self.index.numel())


class Problem:
    """A dataset (split) ready for planning under ``planner``'s semantics.

    Args:
        dataset: any :class:`~deep_irl.data.base.Dataset` (grid maps, TTC lattices, pose lattices).
        planner: the :class:`~deep_irl.planning.PlannerSpec` (default: finite horizon
            ``"demos"``, each demonstration ending at the horizon).
        device: where tensors live.
    """

    def __init__(
        self, dataset: Dataset, planner: PlannerSpec | None = None, device: str | torch.device = "cpu"
    ) -> None:
        self.dataset = dataset
        self.planner = PlannerSpec() if planner is None else planner
        self.device = torch.device(device)
        # State-action rewards (pose lattices) need expert visitations per action.
        self.per_action = dataset.state_action
        inputs = dataset.planner_inputs(self.planner, self.device)
        self.mdp, self.features, self.demos = inputs.mdp, inputs.features, inputs.demos
        self.true_reward, self.cell_size = inputs.true_reward, inputs.cell_size
        # Demonstrations cut short before their goal matter to the goal-conditioned model only.
        self.cut, self.steps_left = inputs.cut, inputs.steps_left
        self.n_maps = dataset.n_maps
        horizon = self.planner.horizon
        if isinstance(horizon, int) and self.demos.max_length > horizon:
            raise DatasetError(
                f"{dataset.source}: a demonstration has {self.demos.max_length} states, more than "
                f"horizon {horizon}. Plan with a longer horizon (or horizon=demos).",
                ("horizon",),
            )

    @property
    def n_channels(self) -> int:
        return self.features.shape[1]

    @property
    def feature_names(self) -> list[str]:
        return list(self.dataset.feature_names)

    def batch_horizon(self, demos: Trajectories) -> int | None:
        """T of a batch with these demonstrations (None: discounted)."""
        h = self.planner.horizon
        if h == "demos":
            return int(demos.planned_steps.max())
        return h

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
        p = self.planner
        if p.align == "start":
            horizons = torch.full_like(lengths, int(p.horizon))
        elif p.horizon == "demos" and (p.horizon_factor != 1.0 or cut is not None):
            horizons = torch.ceil(planned.double() * p.horizon_factor).long()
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
            raise ValueError(f"maps {idx.tolist()} hold no demonstrations")  # callers skip such batches
        horizon = self.batch_horizon(demos)
        starts = demos.starts(mdp, horizon)
        complete = cut_starts = None
        if cut is None:
            expert = demos.visitation(
                mdp, gamma=p.gamma, per_action=self.per_action, dtype=self.features.dtype
            )
        else:
            # Expert counts up to the cell before each cut; the cut cell's reward is in V there.
            prefix = Trajectories(demos.batch, demos.states, lengths - cut.long(), None, horizons)
            expert = prefix.visitation(
                mdp, gamma=p.gamma, per_action=self.per_action, dtype=self.features.dtype
            )
            last = lengths[cut] - 1
            n = torch.nonzero(cut).squeeze(1)
            cut_starts = Starts(
                demos.batch[n],
                demos.states[n, last],
                starts.weight[n] * p.gamma ** last.double(),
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
            p,
            complete,
            cut_starts,
        )

    def map_batches(self, batch_size: int) -> list[torch.Tensor]:
        """All maps in order, in chunks of ``batch_size`` (for evaluation)."""
        return list(torch.arange(self.n_maps, device=self.device).split(batch_size))
