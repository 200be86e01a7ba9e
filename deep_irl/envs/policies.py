"""Driving policies on highway-env (closed-loop evaluation is :mod:`deep_irl.eval.driving`).

A policy is a callable ``policy(env) -> action`` on a (wrapped) highway-env environment; it may
have a ``reset(seed)`` method, called at the start of every episode, and an ``after_step(env)``
method, called after every step (a driver model's decision is only known then). Provided:

* :class:`TTCPlanner`: builds the TTC lattice at every decision, plans on it over the lattice's
  finite horizon for a node reward and takes a root action: the best one (hard value iteration,
  ``choice="greedy"``) or one drawn from the MaxEnt policy of that reward (soft value iteration,
  ``choice="sample"``: the model a learned reward was fitted as; ``temperature`` < 1 sharpens the
  draw towards the best action). ``reward_fn(features (S, F)) ->
  (S,)`` is where a learned reward plugs in, with an optional fixed ``collision_cost`` per step
  in a predicted collision node; ``reward_fn=None`` plans with the environment's own lattice
  reward: that is the expert (:func:`expert_policy`).
* :func:`idle_policy` (always IDLE) and :class:`RandomPolicy` (uniform over the available
  actions).

The experts of :mod:`deep_irl.envs.demos` are such policies; :func:`ego_facts` is what every
recorder reads of the ego after a step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from deep_irl.envs.highway import (
    EXPERT_SETTINGS,
    FASTER,
    IDLE,
    LANE_LEFT,
    LANE_RIGHT,
    SLOWER,
    HighwaySettings,
    TTCLattice,
    settings_lattice,
)
from deep_irl.mdp import TabularMDP
from deep_irl.planning import soft_value_iteration, value_iteration

RewardFn = Callable[[np.ndarray], np.ndarray]

TIE_ORDER: tuple[int, ...] = (IDLE, FASTER, SLOWER, LANE_RIGHT, LANE_LEFT)
"""Among root actions whose values tie (within 1e-9), the first in this order wins."""


class Policy(Protocol):
    def __call__(self, env: Any) -> int: ...


@dataclass
class Decision:
    """One planned decision: the action, its lattice and the root Q-values (-inf: unavailable)."""

    action: int
    lattice: TTCLattice
    q: np.ndarray


CHOICES: tuple[str, ...] = ("greedy", "sample")
"""How :class:`TTCPlanner` picks a root action: the best (hard value iteration) or a draw from the
MaxEnt policy (soft value iteration)."""


def _root_mdp(lattice: TTCLattice) -> tuple[TabularMDP, np.ndarray]:
    """The lattice as a TabularMDP planned from its root, and the availability used: the root is a
    decision node even if the lattice marks it terminal (a collision predicted within the first
    step), with IDLE offered where nothing is."""
    terminal = lattice.terminal.copy()
    terminal[lattice.root] = False
    available = lattice.available.copy()
    if not available[lattice.root].any():
        available[lattice.root, IDLE] = True
    mdp = TabularMDP(
        torch.from_numpy(lattice.next_state),
        available=torch.from_numpy(available),
        terminal=torch.from_numpy(terminal),
    )
    return mdp, available


def plan_root(lattice: TTCLattice, reward: np.ndarray, tie_order: tuple[int, ...] = TIE_ORDER) -> Decision:
    """The best available root action for a node reward (S,) or state-action reward (A, S).

    Hard value iteration (deep_irl.planning.value_iteration) over the lattice's T steps, with
    deep_irl's semantics: each visited node's reward is collected, terminal nodes collect theirs on
    arrival and nothing after. The root is planned as a decision node even if the lattice marks it
    terminal (a collision predicted within the first step): Q(root, a) = r(root[, a]) + V_1(s').
    """
    reward = np.asarray(reward, dtype=np.float64)
    mdp, available = _root_mdp(lattice)
    r = torch.from_numpy(reward).unsqueeze(0)
    plan = value_iteration(mdp, r, horizon=lattice.horizon)
    v1 = plan.values[1, 0].numpy()
    nxt = lattice.next_state[lattice.root]
    r_root = reward[lattice.root] if reward.ndim == 1 else reward[:, lattice.root]
    q = r_root + v1[nxt]
    q = np.where(available[lattice.root], q, -np.inf)
    best = q.max()
    tol = 1e-9 * max(1.0, abs(best))
    action = next(a for a in tie_order if available[lattice.root, a] and q[a] >= best - tol)
    return Decision(int(action), lattice, q)


def root_policy(lattice: TTCLattice, reward: np.ndarray) -> np.ndarray:
    """float64 (A,) the MaxEnt policy at the root for a node reward (S,) or state-action reward
    (A, S): soft value iteration over the lattice's T steps (the planner a reward is fitted with
    on these lattices), the root a decision node as in :func:`plan_root`; 0 where unavailable."""
    mdp, _ = _root_mdp(lattice)
    r = torch.from_numpy(np.asarray(reward, dtype=np.float64)).unsqueeze(0)
    plan = soft_value_iteration(mdp, r, horizon=lattice.horizon)
    p = plan.policy(0)[0, :, lattice.root].double().numpy()
    return p / p.sum()


def sharpened(p: np.ndarray, temperature: float) -> np.ndarray:
    """``p ** (1 / temperature)`` renormalised (0 stays 0): a policy at another temperature."""
    if temperature == 1.0:
        return p
    with np.errstate(divide="ignore"):
        lp = np.log(p) / temperature
    q = np.exp(lp - lp.max())
    return q / q.sum()


class TTCPlanner:
    """Plan on the TTC lattice at every step.

    Args:
        reward_fn: node features (S, F) -> node reward (S,); None: the environment's lattice
            reward (state reward plus lane_change_reward), i.e. the expert.
        settings: lattice horizon and time step (env id and config are the caller's).
        choice: ``"greedy"`` (the best root action) or ``"sample"`` (a draw from the MaxEnt
            policy at the root, :func:`root_policy`; seeded per episode by :meth:`reset`).
        temperature: with ``"sample"``, the draw is from the root policy sharpened to
            ``p(a)^(1/temperature)`` (renormalised: the soft Q-values' softmax at that
            temperature). 1: the MaxEnt policy itself; towards 0: the soft-greedy action. Why:
            the argmax takes the drivers' rarer decisions (lane changes) far less often than they
            do, and the policy itself also draws the actions it gives a small probability at
            every step; at 0.5 a 0.4 / 0.6 choice stays a draw (0.31 / 0.69) while a 0.05 one
            nearly vanishes (docs/highway_results.md, "Safe on every seed"). Greedy ignores it.
        collision_cost: a fixed cost per step in a predicted collision node (the ``collision``
            feature), subtracted from ``reward_fn``'s reward (0: none). Why: the drivers never
            crash, so their decisions seldom weigh a predicted collision against anything and a
            learned reward cannot tell how bad one is; at densities never trained on, such a
            reward drove into slower leaders (docs/highway_results.md, "Safe on every seed").
        seed: the sampling seed until the first :meth:`reset`.
    """

    def __init__(
        self,
        reward_fn: RewardFn | None = None,
        settings: HighwaySettings = EXPERT_SETTINGS,
        choice: str = "greedy",
        collision_cost: float = 0.0,
        temperature: float = 1.0,
        seed: int = 0,
    ):
        if choice not in CHOICES:
            raise ValueError(f"choice must be one of {', '.join(CHOICES)}, got {choice!r}")
        if not (np.isfinite(collision_cost) and collision_cost >= 0):
            raise ValueError(f"collision_cost must be a finite cost >= 0, got {collision_cost}")
        if not (np.isfinite(temperature) and temperature > 0):
            raise ValueError(f"temperature must be a finite number > 0, got {temperature}")
        self.reward_fn = reward_fn
        self.settings = settings
        self.choice = choice
        self.collision_cost = float(collision_cost)
        self.temperature = float(temperature)
        self.rng = np.random.default_rng(seed)
        self.last: Decision | None = None

    def reset(self, seed: int) -> None:
        """Seed the sampling for an episode (drive_policy calls it with the episode's env seed)."""
        self.rng = np.random.default_rng(seed)

    def lattice(self, env: Any) -> TTCLattice:
        """The lattice at the env's current state."""
        return settings_lattice(env, self.settings)

    def reward(self, lattice: TTCLattice) -> np.ndarray:
        """The reward planned with: (S,) from ``reward_fn`` (less ``collision_cost`` on predicted
        collision nodes) or the env's (A, S) / (S,)."""
        if self.reward_fn is None:
            if np.any(lattice.action_reward != 0):
                return lattice.state_action_reward()
            return lattice.env_reward
        r = np.asarray(self.reward_fn(lattice.features), dtype=np.float64).reshape(-1)
        if r.shape != (lattice.n_states,) or not np.all(np.isfinite(r)):
            raise ValueError(
                f"reward_fn must return {lattice.n_states} finite node rewards, got shape {r.shape}"
            )
        if self.collision_cost:
            r = r - self.collision_cost * lattice.features[:, lattice.feature_names.index("collision")]
        return r

    def decide(self, env: Any) -> Decision:
        """Build the lattice, plan, and return the decision (also kept in ``self.last``); with
        ``choice="sample"`` its ``q`` holds the log-policy drawn from (at ``temperature``) at the
        root instead of hard Q-values."""
        lat = self.lattice(env)
        reward = self.reward(lat)
        if self.choice == "greedy":
            self.last = plan_root(lat, reward)
        else:
            p = sharpened(root_policy(lat, reward), self.temperature)
            with np.errstate(divide="ignore"):
                self.last = Decision(int(self.rng.choice(len(p), p=p)), lat, np.log(p))
        return self.last

    def __call__(self, env: Any) -> int:
        return self.decide(env).action


def expert_policy(settings: HighwaySettings = EXPERT_SETTINGS) -> TTCPlanner:
    """The expert: the lattice planner with the environment's own lattice reward."""
    return TTCPlanner(None, settings)


def idle_policy(env: Any) -> int:
    """Always IDLE (keep lane and target speed)."""
    return IDLE


class RandomPolicy:
    """Uniformly random among the actions the env allows now (``get_available_actions``)."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, env: Any) -> int:
        acts = sorted(int(a) for a in env.unwrapped.action_type.get_available_actions())
        return int(self.rng.choice(acts))


# ---------------------------------------------------------------------- the ego
def ego_facts(env: Any) -> tuple[float, bool, int]:
    """(forward speed m/s, in the right-most lane, lane id) of the ego now."""
    u = env.unwrapped
    ego = u.vehicle
    speed = float(ego.speed * np.cos(ego.heading))
    lanes = u.road.network.all_side_lanes(ego.lane_index)
    return speed, int(ego.lane_index[2]) == len(lanes) - 1, int(ego.lane_index[2])
