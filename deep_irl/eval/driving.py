"""Closed-loop evaluation of a lattice reward: drive highway-env with the policy that plans on the
TTC lattice under the learned reward, against the expert, IDLE and random baselines.

Also: what the learned reward says about each feature (partial dependence of the reward on
collision risk, lane and speed, as plots) and whether it ranks them the way the environment's
reward does (the sign of Spearman's rank correlation between feature and reward over the
lattice nodes of a dataset, for the learned and for the environment's reward).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from deep_irl.data import LatticeDataset
from deep_irl.rewards import RewardNet

# Features whose ranking the environment's reward fixes (docs/highway.md): collision risk lowers
# it, the right-most lane and speed raise it.
RANKED_FEATURES = ("risk", "collision", "lane", "rightmost", "speed")


def reward_fn(model: RewardNet):
    """Node features (S, F) -> rewards (S,) with ``model`` (what LatticePlanner calls)."""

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


def baseline_policy(name: str, settings, style: str = "vi", seed: int = 0, feature_names=None):
    """A baseline policy by name: expert (the style's driver model, or the VI expert for ``vi``),
    idle, random, speed_risk, caution (the safety-only reward -risk)."""
    from deep_irl.envs.drivers import DRIVER_MODELS, DriverPolicy
    from deep_irl.envs.driving import LatticePlanner, RandomPolicy, expert_policy, idle_policy
    from deep_irl.envs.highway import DRIVER_FEATURE_NAMES, FEATURE_NAMES

    if name == "expert":
        return DriverPolicy(style) if style in DRIVER_MODELS else expert_policy(settings)
    if name == "idle":
        return idle_policy
    if name == "random":
        return RandomPolicy(seed)
    if name in BASELINE_REWARDS:
        names = feature_names or (DRIVER_FEATURE_NAMES if settings.traffic else FEATURE_NAMES)
        return LatticePlanner(BASELINE_REWARDS[name](names), settings)
    raise ValueError(f"unknown baseline {name!r}: expected expert, idle, random, speed_risk or caution")


def closed_loop(
    model: RewardNet,
    episodes: int = 50,
    seed: int = 1000,
    baselines: tuple[str, ...] = ("expert", "idle", "random"),
    progress=None,
    settings=None,
    style: str = "vi",
) -> dict:
    """Drive ``episodes`` seeded episodes with each policy; returns {policy: metrics} (crash rate,
    mean return under the env's reward, mean speed, right-lane share, lane changes per km, ...;
    deep_irl.envs.driving.evaluate). ``settings``: the environment (None: the VI expert's);
    ``style``: whose driver model the ``expert`` baseline is."""
    from deep_irl.envs.driving import LatticePlanner, evaluate
    from deep_irl.envs.highway import EXPERT_SETTINGS

    settings = EXPERT_SETTINGS if settings is None else settings
    policies = {"learned": LatticePlanner(reward_fn(model), settings)}
    for name in baselines:
        policies[name] = baseline_policy(name, settings, style, seed)
    out = {}
    for name, policy in policies.items():
        res = evaluate(policy, episodes, seed=seed, settings=settings, progress=progress, label=name)
        out[name] = {k: v for k, v in res.items() if not isinstance(v, list)}
    return out


def record_learned_episode(model: RewardNet, seed: int = 1000, settings=None) -> np.ndarray:
    """(T, H, W, 3) uint8 frames of one episode driven by the learned reward."""
    from deep_irl.envs.driving import LatticePlanner, record_episode
    from deep_irl.envs.highway import EXPERT_SETTINGS

    settings = EXPERT_SETTINGS if settings is None else settings
    return record_episode(LatticePlanner(reward_fn(model), settings), seed=seed, settings=settings)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if np.all(x == x[0]) or np.all(y == y[0]):
        return 0.0
    return float(spearmanr(x, y).statistic)


def reward_ranking(model: RewardNet, dataset: LatticeDataset) -> dict:
    """For each ranked feature: Spearman(feature, learned reward), Spearman(feature, env reward)
    over the live (non-padding) nodes of ``dataset``, and whether their signs agree."""
    if dataset.true_reward is None:
        raise ValueError("reward_ranking needs the environment's reward (LatticeDataset.true_reward)")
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


def partial_dependence(model: RewardNet, dataset: LatticeDataset, feature: str, grid: int = 11):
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


def reward_feature_figure(model: RewardNet, dataset: LatticeDataset, features=("risk", "lane", "speed")):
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
