"""Closed-loop driving evaluation on highway-env: episodes driven by any policy
(:func:`run_episode`, :func:`drive_policy`, :func:`merge_drives`, :func:`record_episode`), and
a learned TTC-lattice reward driven against the expert, IDLE, random and fixed-reward baselines
(:func:`closed_loop`).

:func:`drive_policy` runs episodes and reports crash rate, return under the environment's
reward, speed, right-most-lane share, episode lengths, lane changes per km, leader headways and
the action histogram.

Also: what the learned reward says about each feature (partial dependence of the reward on
collision risk, lane and speed, as plots) and whether it ranks them the way the environment's
reward does (the sign of Spearman's rank correlation between feature and reward over the
lattice nodes of a dataset, for the learned and for the environment's reward).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from deep_irl.data import TTCLatticeDataset
from deep_irl.envs.drivers import DRIVER_MODELS, DriverPolicy
from deep_irl.envs.highway import (
    ACTION_NAMES,
    DRIVER_FEATURE_NAMES,
    EXPERT_SETTINGS,
    FEATURE_NAMES,
    N_ACTIONS,
    HighwaySettings,
    make_env,
)
from deep_irl.envs.policies import (
    Policy,
    RandomPolicy,
    TTCPlanner,
    ego_facts,
    expert_policy,
    idle_policy,
)
from deep_irl.envs.traffic import leader_headway
from deep_irl.rewards import RewardNet


# ---------------------------------------------------------------------- episodes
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


def drive_policy(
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
    ``headways`` (every finite leader headway after a step, s), ``mean_headway``,
    ``episode_headways`` (each episode's mean headway, nan without a leader), ``wall_s``, and
    the totals behind the means (``steps``, ``lane_changes``, ``distance_km``), so that
    :func:`merge_drives` can join drives of consecutive seed ranges exactly.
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
    per_episode = [np.asarray(r["headways"], dtype=np.float64) for r in records]
    per_episode = [
        float(h[np.isfinite(h)].mean()) if np.isfinite(h).any() else float("nan") for h in per_episode
    ]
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
        "episode_headways": per_episode,
        "wall_s": time.perf_counter() - t0,
        "steps": int(sum(lengths)),
        "lane_changes": int(changes),
        "distance_km": float(km),
    }


def merge_drives(parts: list[dict]) -> dict:
    """One :func:`drive_policy` summary from summaries of consecutive seed ranges (in order): what
    ``drive_policy`` over all their episodes returns (wall_s summed), so that long evaluations can be
    driven, cached and resumed in chunks."""
    if not parts:
        raise ValueError("merge_drives needs at least one summary")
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
        "episode_headways": [x for p in parts for x in p.get("episode_headways", [])],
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


# ---------------------------------------------------------------------- a learned reward against baselines
# Features whose ranking the environment's reward fixes (docs/highway.md): collision risk lowers
# it, the right-most lane and speed raise it.
RANKED_FEATURES = ("risk", "collision", "lane", "rightmost", "speed")


def reward_fn(model: RewardNet):
    """Node features (S, F) -> rewards (S,) with ``model`` (what TTCPlanner calls)."""

    def fn(features: np.ndarray) -> np.ndarray:
        return model.predict(np.asarray(features, dtype=np.float32).T[None])[0]

    return fn


def speed_risk_reward(feature_names) -> Callable[[np.ndarray], np.ndarray]:
    """The untuned two-term reward ``speed - risk`` on node features (S, F) (a baseline: it needs
    no data)."""
    names = list(feature_names)
    k_speed, k_risk = names.index("speed"), names.index("risk")

    def fn(features: np.ndarray) -> np.ndarray:
        return features[:, k_speed] - features[:, k_risk]

    return fn


def caution_reward(feature_names) -> Callable[[np.ndarray], np.ndarray]:
    """The safety-only reward ``-risk`` on node features (S, F): a baseline that shows what the
    lattice planner does when nothing but avoiding predicted conflicts counts (how few crashes the
    lattice allows, and at what speed)."""
    k_risk = list(feature_names).index("risk")

    def fn(features: np.ndarray) -> np.ndarray:
        return -features[:, k_risk]

    return fn


# the baselines that plan on the lattice with a fixed reward (name -> reward on node features)
BASELINE_REWARDS = {"speed_risk": speed_risk_reward, "caution": caution_reward}
#: every baseline closed_loop drives beside the learned reward
BASELINES = ("expert", "idle", "random", "bc", *BASELINE_REWARDS)


def baseline_policy(name: str, settings, style: str = "vi", seed: int = 0, feature_names=None):
    """A baseline policy by name: expert (the style's driver model, or the VI expert for ``vi``),
    idle, random, speed_risk, caution (the safety-only reward -risk)."""
    if name == "expert":
        return DriverPolicy(style) if style in DRIVER_MODELS else expert_policy(settings)
    if name == "idle":
        return idle_policy
    if name == "random":
        return RandomPolicy(seed)
    if name in BASELINE_REWARDS:
        names = feature_names or (DRIVER_FEATURE_NAMES if settings.traffic else FEATURE_NAMES)
        return TTCPlanner(BASELINE_REWARDS[name](names), settings)
    raise ValueError(f"unknown baseline {name!r}: expected expert, idle, random, speed_risk or caution")


class ClassifierPolicy:
    """Behaviour cloning in closed loop: the classifier's most likely action at the lattice root
    (:mod:`deep_irl.training.bc`)."""

    def __init__(self, model, settings: HighwaySettings) -> None:
        self.model, self.planner = model, TTCPlanner(None, settings)

    def __call__(self, env) -> int:
        from deep_irl.training.bc import classifier_inputs, predict_actions

        lat = self.planner.lattice(env)
        x, av = classifier_inputs(
            lat.features[None], lat.next_state[None], lat.available[None], np.array([lat.root])
        )
        return int(predict_actions(self.model, x, av)[0])


def agreement(
    kind: str, lattices: list, actions, *, model: RewardNet | None = None, classifier=None
) -> float:
    """Share of the expert's decisions (``lattices``, ``actions``: its own states, recorded by
    :class:`~deep_irl.envs.demos.RecordingExpert`) on which a policy picks the same meta-action:
    ``kind`` learned (plans on ``model``'s reward), bc (``classifier``), a fixed-reward baseline,
    idle, random (its expected agreement) or expert (1)."""
    from deep_irl.envs.policies import plan_root

    a = np.asarray(actions)
    if not len(a):
        return float("nan")
    if kind == "expert":
        return 1.0
    if kind == "idle":
        return float(np.mean(a == ACTION_NAMES.index("IDLE")))
    if kind == "random":
        return float(
            np.mean(
                [
                    lat.available[lat.root, x] / lat.available[lat.root].sum()
                    for lat, x in zip(lattices, a, strict=True)
                ]
            )
        )
    if kind == "bc":
        from deep_irl.training.bc import classifier_inputs, predict_actions

        x, av = classifier_inputs(
            np.stack([lat.features for lat in lattices]),
            np.stack([lat.next_state for lat in lattices]),
            np.stack([lat.available for lat in lattices]),
            np.array([lat.root for lat in lattices]),
        )
        return float(np.mean(predict_actions(classifier, x, av) == a))
    fn = reward_fn(model) if kind == "learned" else BASELINE_REWARDS[kind](lattices[0].feature_names)
    pred = [plan_root(lat, np.asarray(fn(lat.features), dtype=np.float64)).action for lat in lattices]
    return float(np.mean(np.asarray(pred) == a))


def against_expert(results: dict, expert: dict) -> None:
    """In place: each policy's distance to the expert's driving, beside its own metrics:
    ``headway_w1`` (Wasserstein-1 distance, s, between its leader-headway distribution and the
    expert's; scipy) and ``lane_change_gap`` (|its lane changes per km - the expert's|)."""
    from scipy.stats import wasserstein_distance

    for res in results.values():
        h = res.get("headways")
        h = [] if h is None else h
        res["headway_w1"] = (
            float(wasserstein_distance(h, expert["headways"]))
            if len(h) and len(expert["headways"])
            else float("nan")
        )
        res["lane_change_gap"] = abs(res["lane_changes_per_km"] - expert["lane_changes_per_km"])


def closed_loop(
    model: RewardNet,
    episodes: int = 50,
    seed: int = 1000,
    baselines: tuple[str, ...] = ("expert", "idle", "random"),
    progress=None,
    settings=None,
    style: str = "vi",
    classifier=None,
    choice: str = "greedy",
    collision_cost: float = 0.0,
    temperature: float = 1.0,
) -> dict:
    """Drive ``episodes`` seeded episodes with each policy; returns {policy: metrics} (crash rate,
    mean return under the env's reward, mean speed, right-lane share, lane changes per km, ...;
    :func:`drive_policy`). ``settings``: the environment (None: the VI expert's);
    ``style``: whose driver model the ``expert`` baseline is; ``classifier``: the behaviour
    cloning model the ``bc`` baseline drives; ``choice``, ``collision_cost`` and ``temperature``:
    how the learned reward's planner picks its action, its fixed collision cost and the draw's
    temperature (:class:`TTCPlanner`). With the expert among the baselines every policy
    also gets its ``headway_w1``, ``lane_change_gap`` (:func:`against_expert`) and ``agreement``
    with the expert's decisions on the expert's own states (:func:`agreement`)."""
    from deep_irl.envs.demos import STYLES, RecordingExpert

    settings = EXPERT_SETTINGS if settings is None else settings
    policies = {
        "learned": TTCPlanner(
            reward_fn(model), settings, choice=choice, collision_cost=collision_cost, temperature=temperature
        )
    }
    for name in baselines:
        if name == "bc":
            if classifier is None:
                raise ValueError("the bc baseline needs a classifier (deep_irl.training.bc.train_classifier)")
            policies[name] = ClassifierPolicy(classifier, settings)
        elif name == "expert" and style in STYLES:
            policies[name] = RecordingExpert(style, settings)
        else:
            policies[name] = baseline_policy(name, settings, style, seed)
    full = {}
    for name, policy in policies.items():
        full[name] = drive_policy(
            policy, episodes, seed=seed, settings=settings, progress=progress, label=name
        )
    expert = policies.get("expert")
    if isinstance(expert, RecordingExpert):
        against_expert(full, full["expert"])
        for name, res in full.items():
            res["agreement"] = agreement(
                name, expert.lattices, expert.actions, model=model, classifier=classifier
            )
    return {name: {k: v for k, v in res.items() if not isinstance(v, list)} for name, res in full.items()}


def record_learned_episode(
    model: RewardNet,
    seed: int = 1000,
    settings=None,
    choice: str = "greedy",
    collision_cost: float = 0.0,
    temperature: float = 1.0,
) -> np.ndarray:
    """(T, H, W, 3) uint8 frames of one episode driven by the learned reward."""
    settings = EXPERT_SETTINGS if settings is None else settings
    policy = TTCPlanner(
        reward_fn(model), settings, choice=choice, collision_cost=collision_cost, temperature=temperature
    )
    return record_episode(policy, seed=seed, settings=settings)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if np.all(x == x[0]) or np.all(y == y[0]):
        return 0.0
    return float(spearmanr(x, y).statistic)


def reward_ranking(model: RewardNet, dataset: TTCLatticeDataset) -> dict:
    """For each ranked feature: Spearman(feature, learned reward), Spearman(feature, env reward)
    over the live (non-padding) nodes of ``dataset``, and whether their signs agree."""
    if dataset.true_reward is None:
        raise ValueError("reward_ranking needs the environment's reward (TTCLatticeDataset.true_reward)")
    feats = dataset.node_features  # (N, S, F)
    learned = model.predict(np.transpose(feats, (0, 2, 1)))  # (N, S)
    live = ~dataset.terminal | (dataset.true_reward != 0)
    if "n_real" in dataset.extras:
        live &= np.arange(feats.shape[1])[None] < np.asarray(dataset.extras["n_real"])[:, None]
    out = {}
    names = list(dataset.feature_names)
    for f in RANKED_FEATURES:
        if f not in names:
            continue
        x = feats[..., names.index(f)][live]
        rl = _spearman(x, learned[live])
        re = _spearman(x, dataset.true_reward[live])
        out[f] = {"learned": rl, "env": re, "agrees": bool(np.sign(rl) == np.sign(re))}
    return out


def partial_dependence(model: RewardNet, dataset: TTCLatticeDataset, feature: str, grid: int = 11):
    """Mean learned reward over the dataset's nodes with ``feature`` set to each grid value
    (features are in [0, 1]): (values, mean reward)."""
    names = list(dataset.feature_names)
    k = names.index(feature)
    feats = dataset.node_features.reshape(-1, len(names))
    feats = feats[np.random.default_rng(0).permutation(len(feats))[:5000]]
    values = np.linspace(0.0, 1.0, grid)
    means = []
    for v in values:
        x = feats.copy()
        x[:, k] = v
        means.append(float(model.predict(x.T[None])[0].mean()))
    return values, np.array(means)


def reward_feature_figure(model: RewardNet, dataset: TTCLatticeDataset, features=("risk", "lane", "speed")):
    """A matplotlib figure: learned reward against each feature (partial dependence)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4 * len(features), 3))
    for i, f in enumerate(features):
        ax = fig.add_subplot(1, len(features), i + 1)
        x, y = partial_dependence(model, dataset, f)
        ax.plot(x, y, marker="o")
        ax.set_xlabel(f)
        ax.set_ylabel("learned reward (mean over nodes)")
        ax.set_title(f"reward vs {f}")
    fig.tight_layout()
    return fig
