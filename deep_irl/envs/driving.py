"""Closed-loop driving on highway-env: policies, evaluation, video frames.

A policy is a callable ``policy(env) -> action`` on a (wrapped) highway-env environment; it may
have a ``reset(seed)`` method, called at the start of every episode, and an ``after_step(env)``
method, called after every step (a driver model's decision is only known then). Provided:

* :class:`LatticePlanner`: builds the TTC lattice at every decision, plans on it with hard value
  iteration over the lattice's finite horizon for a node reward and takes the best available
  root action. ``reward_fn(features (S, F)) -> (S,)`` is where a learned reward plugs in;
  ``reward_fn=None`` plans with the environment's own lattice reward: that is the expert
  (:func:`expert_policy`).
* :func:`idle_policy` (always IDLE) and :class:`RandomPolicy` (uniform over the available
  actions).

:func:`evaluate` runs episodes and reports crash rate, return under the environment's reward,
speed, right-most-lane share, episode lengths and the action histogram; :func:`record_episode`
returns rgb_array frames.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from deep_irl.envs.highway import (
    ACTION_NAMES,
    EXPERT_SETTINGS,
    FASTER,
    IDLE,
    LANE_LEFT,
    LANE_RIGHT,
    N_ACTIONS,
    SLOWER,
    HighwaySettings,
    Lattice,
    make_env,
    settings_lattice,
)
from deep_irl.envs.traffic import leader_headway
from deep_irl.mdp import TabularMDP
from deep_irl.planning import value_iteration

RewardFn = Callable[[np.ndarray], np.ndarray]

TIE_ORDER: tuple[int, ...] = (IDLE, FASTER, SLOWER, LANE_RIGHT, LANE_LEFT)
"""Among root actions whose values tie (within 1e-9), the first in this order wins."""


class Policy(Protocol):
    def __call__(self, env: Any) -> int: ...


@dataclass
class Decision:
    """One planned decision: the action, its lattice and the root Q-values (-inf: unavailable)."""

    action: int
    lattice: Lattice
    q: np.ndarray


def plan_root(lattice: Lattice, reward: np.ndarray, tie_order: tuple[int, ...] = TIE_ORDER) -> Decision:
    """The best available root action for a node reward (S,) or state-action reward (A, S).

    Hard value iteration (deep_irl.planning.value_iteration) over the lattice's T steps, with
    deep_irl's semantics: each visited node's reward is collected, terminal nodes collect theirs on
    arrival and nothing after. The root is planned as a decision node even if the lattice marks it
    terminal (a collision predicted within the first step): Q(root, a) = r(root[, a]) + V_1(s').
    """
    reward = np.asarray(reward, dtype=np.float64)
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


class LatticePlanner:
    """Plan on the TTC lattice at every step.

    Args:
        reward_fn: node features (S, F) -> node reward (S,); None: the environment's lattice
            reward (state reward plus lane_change_reward), i.e. the expert.
        settings: lattice horizon and time step (env id and config are the caller's).
    """

    def __init__(self, reward_fn: RewardFn | None = None, settings: HighwaySettings = EXPERT_SETTINGS):
        self.reward_fn = reward_fn
        self.settings = settings
        self.last: Decision | None = None

    def lattice(self, env: Any) -> Lattice:
        """The lattice at the env's current state."""
        return settings_lattice(env, self.settings)

    def reward(self, lattice: Lattice) -> np.ndarray:
        """The reward planned with: (S,) from ``reward_fn`` or the env's (A, S) / (S,)."""
        if self.reward_fn is None:
            if np.any(lattice.action_reward != 0):
                return lattice.state_action_reward()
            return lattice.env_reward
        r = np.asarray(self.reward_fn(lattice.features), dtype=np.float64).reshape(-1)
        if r.shape != (lattice.n_states,) or not np.all(np.isfinite(r)):
            raise ValueError(
                f"reward_fn must return {lattice.n_states} finite node rewards, got shape {r.shape}"
            )
        return r

    def decide(self, env: Any) -> Decision:
        """Build the lattice, plan, and return the decision (also kept in ``self.last``)."""
        lat = self.lattice(env)
        self.last = plan_root(lat, self.reward(lat))
        return self.last

    def __call__(self, env: Any) -> int:
        return self.decide(env).action


def expert_policy(settings: HighwaySettings = EXPERT_SETTINGS) -> LatticePlanner:
    """The expert: the lattice planner with the environment's own lattice reward."""
    return LatticePlanner(None, settings)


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


# ---------------------------------------------------------------------- evaluation
def ego_facts(env: Any) -> tuple[float, bool, int]:
    """(forward speed m/s, in the right-most lane, lane id) of the ego now."""
    u = env.unwrapped
    ego = u.vehicle
    speed = float(ego.speed * np.cos(ego.heading))
    lanes = u.road.network.all_side_lanes(ego.lane_index)
    return speed, int(ego.lane_index[2]) == len(lanes) - 1, int(ego.lane_index[2])


def run_episode(
    policy: Policy | Callable[[Any], int],
    env: Any,
    seed: int,
    max_steps: int | None = None,
    on_step: Callable[[dict], None] | None = None,
) -> dict:
    """One episode from ``env.reset(seed=seed)``; returns its record.

    ``on_step`` (optional) receives, before each step, ``{"step", "action", "env"}``. Besides the
    actions the record holds, after every step, the ego's lane id (``lanes``, the lane at reset
    first), its time headway to its leader (``headways``, s, nan without one: :func:`leader_headway`)
    and the distance driven (``distance_m``, forward speed x policy period, summed).
    """
    if hasattr(policy, "reset"):
        policy.reset(seed)
    env.reset(seed=seed)
    dt = 1.0 / float(env.unwrapped.config["policy_frequency"])
    ret, steps, crashed, dist = 0.0, 0, False, 0.0
    speeds, right, actions = [], [], []
    lanes, headways = [ego_facts(env)[2]], []
    while True:
        a = int(policy(env))
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"policy returned action {a}, outside 0..{N_ACTIONS - 1}")
        if on_step is not None:
            on_step({"step": steps, "action": a, "env": env})
        _, r, terminated, truncated, info = env.step(a)
        if hasattr(policy, "after_step"):
            policy.after_step(env)
        ret += float(r)
        steps += 1
        actions.append(a)
        s, rl, lane = ego_facts(env)
        speeds.append(s)
        right.append(rl)
        lanes.append(lane)
        headways.append(leader_headway(env))
        dist += max(s, 0.0) * dt
        crashed = bool(info.get("crashed", env.unwrapped.vehicle.crashed))
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            break
    return {
        "seed": seed,
        "return": ret,
        "length": steps,
        "crashed": crashed,
        "speeds": speeds,
        "rightmost": right,
        "actions": actions,
        "lanes": lanes,
        "headways": headways,
        "distance_m": dist,
    }


def evaluate(
    policy: Policy | Callable[[Any], int],
    episodes: int,
    seed: int = 0,
    settings: HighwaySettings = EXPERT_SETTINGS,
    max_steps: int | None = None,
    progress: Callable[..., None] | None = None,
    label: str = "policy",
) -> dict:
    """Run ``episodes`` episodes (seeds seed, seed + 1, ...) and summarise; ``progress`` (e.g.
    ``logging.info``) gets a line about every 10% of the episodes.

    Returns a dict: ``episodes``, ``crashes``, ``crash_rate``, ``mean_return`` (the env's
    reward, summed per episode), ``returns``, ``mean_speed`` (m/s, forward speed after each
    step, over all steps), ``right_lane_share`` (share of steps ending in the right-most lane),
    ``episode_lengths``, ``mean_length``, ``crashed`` (per episode), ``action_histogram`` (name ->
    count), ``action_share``, ``lane_changes_per_km`` (changes of the ego's lane id, over the
    distance driven), ``lane_share`` (share of steps ending in each lane, left-most first),
    ``headways`` (every finite leader headway after a step, s), ``mean_headway``, ``wall_s``, and
    the totals behind the means (``steps``, ``lane_changes``, ``distance_km``), so that
    :func:`merge_evaluations` can join evaluations of consecutive seed ranges exactly.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    cap = settings.max_steps if max_steps is None else max_steps
    env = make_env(settings)
    n_lanes = int(env.unwrapped.config.get("lanes_count", 1))
    t0 = time.perf_counter()
    records: list[dict] = []
    try:
        every = max(1, episodes // 10)
        for k in range(episodes):
            records.append(run_episode(policy, env, seed + k, cap))
            if progress is not None and ((k + 1) % every == 0 or k + 1 == episodes):
                done = k + 1
                crashes = sum(r["crashed"] for r in records)
                elapsed = time.perf_counter() - t0
                progress(
                    "driving %s: %d/%d episodes, %d crashes, %.0f s (eta %.0f s)",
                    label,
                    done,
                    episodes,
                    crashes,
                    elapsed,
                    elapsed / done * (episodes - done),
                )
    finally:
        env.close()
    counts = np.bincount(np.concatenate([r["actions"] for r in records]), minlength=N_ACTIONS)
    speeds = np.concatenate([r["speeds"] for r in records])
    right = np.concatenate([r["rightmost"] for r in records])
    crashes = int(sum(r["crashed"] for r in records))
    returns = [float(r["return"]) for r in records]
    lengths = [int(r["length"]) for r in records]
    changes = sum(int(np.count_nonzero(np.diff(r["lanes"]))) for r in records)
    km = sum(r["distance_m"] for r in records) / 1000.0
    lanes = np.concatenate([r["lanes"][1:] for r in records]).astype(np.int64)
    headways = np.concatenate([r["headways"] for r in records])
    headways = headways[np.isfinite(headways)]
    return {
        "episodes": episodes,
        "seed": seed,
        "crashes": crashes,
        "crash_rate": crashes / episodes,
        "mean_return": float(np.mean(returns)),
        "returns": returns,
        "mean_speed": float(speeds.mean()),
        "right_lane_share": float(right.mean()),
        "episode_lengths": lengths,
        "mean_length": float(np.mean(lengths)),
        "crashed": [bool(r["crashed"]) for r in records],
        "action_histogram": {name: int(c) for name, c in zip(ACTION_NAMES, counts, strict=True)},
        "action_share": {name: float(c / counts.sum()) for name, c in zip(ACTION_NAMES, counts, strict=True)},
        "lane_changes_per_km": changes / km if km > 0 else 0.0,
        "lane_share": (np.bincount(lanes, minlength=n_lanes) / len(lanes)).tolist(),
        "headways": headways.tolist(),
        "mean_headway": float(headways.mean()) if len(headways) else float("nan"),
        "wall_s": time.perf_counter() - t0,
        "steps": int(sum(lengths)),
        "lane_changes": int(changes),
        "distance_km": float(km),
    }


def merge_evaluations(parts: list[dict]) -> dict:
    """One :func:`evaluate` summary from summaries of consecutive seed ranges (in order): what
    ``evaluate`` over all their episodes returns (wall_s summed), so that long evaluations can be
    driven, cached and resumed in chunks."""
    if not parts:
        raise ValueError("merge_evaluations needs at least one evaluation")
    for a, b in zip(parts, parts[1:], strict=False):
        if b["seed"] != a["seed"] + a["episodes"]:
            raise ValueError(
                f"evaluations are not consecutive: seeds {a['seed']}+{a['episodes']} then {b['seed']}"
            )

    def cat(key: str) -> list:
        return [x for p in parts for x in p[key]]

    episodes = sum(p["episodes"] for p in parts)
    steps = sum(p["steps"] for p in parts)
    crashes = sum(p["crashes"] for p in parts)
    km = sum(p["distance_km"] for p in parts)
    changes = sum(p["lane_changes"] for p in parts)
    counts = {name: sum(p["action_histogram"][name] for p in parts) for name in ACTION_NAMES}
    total = sum(counts.values())
    returns, lengths, headways = cat("returns"), cat("episode_lengths"), cat("headways")
    lanes = np.sum([np.asarray(p["lane_share"]) * p["steps"] for p in parts], axis=0)

    def step_mean(key: str) -> float:
        return float(sum(p[key] * p["steps"] for p in parts) / steps)

    return {
        "episodes": episodes,
        "seed": parts[0]["seed"],
        "crashes": crashes,
        "crash_rate": crashes / episodes,
        "mean_return": float(np.mean(returns)),
        "returns": returns,
        "mean_speed": step_mean("mean_speed"),
        "right_lane_share": step_mean("right_lane_share"),
        "episode_lengths": lengths,
        "mean_length": float(np.mean(lengths)),
        "crashed": cat("crashed"),
        "action_histogram": counts,
        "action_share": {name: float(c / total) for name, c in counts.items()},
        "lane_changes_per_km": changes / km if km > 0 else 0.0,
        "lane_share": (lanes / steps).tolist(),
        "headways": headways,
        "mean_headway": float(np.mean(headways)) if len(headways) else float("nan"),
        "wall_s": sum(p["wall_s"] for p in parts),
        "steps": steps,
        "lane_changes": changes,
        "distance_km": km,
    }


def record_episode(
    policy: Policy | Callable[[Any], int],
    seed: int = 0,
    settings: HighwaySettings = EXPERT_SETTINGS,
    max_steps: int | None = None,
) -> np.ndarray:
    """Frames (T, H, W, 3) uint8 of one episode (rgb_array rendering: after reset and each step)."""
    cap = settings.max_steps if max_steps is None else max_steps
    env = make_env(settings, render_mode="rgb_array")
    frames: list[np.ndarray] = []
    try:
        if hasattr(policy, "reset"):
            policy.reset(seed)
        env.reset(seed=seed)
        frames.append(np.asarray(env.render(), dtype=np.uint8))
        steps = 0
        while True:
            _, _, terminated, truncated, _ = env.step(int(policy(env)))
            frames.append(np.asarray(env.render(), dtype=np.uint8))
            steps += 1
            if terminated or truncated or (cap is not None and steps >= cap):
                break
    finally:
        env.close()
    return np.stack(frames)
