"""Collect expert decisions on highway-env's TTC lattice into a TTCLatticeDataset (docs/highway.md).

Every decision step of every episode becomes one lattice of the dataset: the lattice the expert
planned on (next_state, available, terminal), its node features, the env's lattice reward as
``true_reward``, and the decision as the node sequence [root, next_state[root, a]] with actions [a]
([root] with [a] when the lattice marks the root terminal, a collision predicted within the first
step). Crashed episodes are dropped by default (``keep_crashed: true`` keeps them, flagged in
``extras["crashed"]``).

Run from the checkout (writes data/highway.npz and a summary into the Hydra output folder):

    OMP_NUM_THREADS=1 python scripts/collect_highway.py
    OMP_NUM_THREADS=1 python scripts/collect_highway.py episodes=40 seed=1 output=highway_big.npz
"""

from __future__ import annotations

import json
import os
import time
from typing import Any

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

import deep_irl
from deep_irl.data import TTCLatticeDataset
from deep_irl.envs.highway import ACTION_NAMES, FEATURE_NAMES, HighwaySettings, TTCLattice, make_env
from deep_irl.envs.policies import ego_facts, expert_policy


def collect(
    settings: HighwaySettings,
    episodes: int,
    seed: int = 0,
    keep_crashed: bool = False,
    max_steps: int | None = None,
) -> tuple[TTCLatticeDataset, dict]:
    """Run the expert for ``episodes`` episodes (seeds seed, seed + 1, ...) and record every
    decision. Returns the dataset and a summary (crashes, decisions, wall time)."""
    env = make_env(settings)
    policy = expert_policy(settings)
    cap = settings.max_steps if max_steps is None else max_steps
    lattices: list[TTCLattice] = []
    rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {"episodes": episodes, "crashed_episodes": [], "episode_lengths": []}
    t0 = time.perf_counter()
    try:
        for k in range(episodes):
            env.reset(seed=seed + k)
            ep_lat, ep_rows, crashed, steps = [], [], False, 0
            while True:
                speed, _, _ = ego_facts(env)
                dec = policy.decide(env)
                _, r, terminated, truncated, info = env.step(dec.action)
                crashed = bool(info.get("crashed", env.unwrapped.vehicle.crashed))
                h, i, _ = dec.lattice.root_state
                ep_lat.append(dec.lattice)
                ep_rows.append(
                    {
                        "episode": k,
                        "seed": seed + k,
                        "step": steps,
                        "speed": speed,
                        "speed_index": h,
                        "lane": i,
                        "reward": float(r),
                        "root": dec.lattice.root,
                        "action": dec.action,
                        "root_terminal": bool(dec.lattice.terminal[dec.lattice.root]),
                    }
                )
                steps += 1
                if terminated or truncated or (cap is not None and steps >= cap):
                    break
            summary["episode_lengths"].append(steps)
            if crashed:
                summary["crashed_episodes"].append(k)
                if not keep_crashed:
                    continue
            for row in ep_rows:
                row["crashed"] = crashed
            lattices.extend(ep_lat)
            rows.extend(ep_rows)
            if (k + 1) % max(1, episodes // 10) == 0 or k + 1 == episodes:
                el = time.perf_counter() - t0
                print(
                    f"  episode {k + 1}/{episodes}: {len(rows)} decisions kept, "
                    f"{len(summary['crashed_episodes'])} crashed, {el:.0f} s (eta {el / (k + 1) * (episodes - k - 1):.0f} s)",
                    flush=True,
                )
    finally:
        env.close()
    if not lattices:
        raise RuntimeError(f"no decisions kept: all {episodes} episodes crashed (keep_crashed=false)")
    S = max(lat.n_states for lat in lattices)
    pads = [lat.padded(S) for lat in lattices]
    trajectories, actions = [], []
    for lat, row in zip(lattices, rows, strict=True):
        a = row["action"]
        if lat.terminal[lat.root]:
            trajectories.append(np.array([lat.root], dtype=np.int64))
        else:
            trajectories.append(np.array([lat.root, lat.next_state[lat.root, a]], dtype=np.int64))
        actions.append(np.array([a], dtype=np.int64))
    extras = {
        "episode": np.array([r["episode"] for r in rows], dtype=np.int64),
        "seed": np.array([r["seed"] for r in rows], dtype=np.int64),
        "step": np.array([r["step"] for r in rows], dtype=np.int64),
        "speed": np.array([r["speed"] for r in rows], dtype=np.float32),
        "speed_index": np.array([r["speed_index"] for r in rows], dtype=np.int64),
        "lane": np.array([r["lane"] for r in rows], dtype=np.int64),
        "crashed": np.array([r["crashed"] for r in rows], dtype=bool),
        "reward": np.array([r["reward"] for r in rows], dtype=np.float32),
        "root": np.array([r["root"] for r in rows], dtype=np.int64),
        "root_terminal": np.array([r["root_terminal"] for r in rows], dtype=bool),
        "n_real": np.array([lat.n_real for lat in lattices], dtype=np.int64),
        "grid_shape": np.array([lat.shape for lat in lattices], dtype=np.int64),
    }
    import highway_env

    summary.update(
        crashes=len(summary["crashed_episodes"]),
        crash_rate=len(summary["crashed_episodes"]) / episodes,
        decisions=len(rows),
        kept_episodes=len({r["episode"] for r in rows}),
        wall_s=time.perf_counter() - t0,
    )
    meta = {
        "generator": "scripts/collect_highway.py",
        "deep_irl_version": deep_irl.__version__,
        "highway_env_version": getattr(highway_env, "__version__", "unknown"),
        "env_id": settings.env_id,
        "env_config": dict(settings.config),
        "horizon_s": settings.horizon_s,
        "time_quantization": settings.time_quantization,
        "episodes": episodes,
        "seed": seed,
        "max_steps": cap,
        "keep_crashed": keep_crashed,
        "crashed_episodes": summary["crashed_episodes"],
        "action_reward": [float(x) for x in lattices[0].action_reward],
        "decision": "nodes [root, next_state[root, a]] with actions [a]; [root] with [a] if root terminal",
        "true_reward": "finite_mdp state reward on each node (action reward in meta.action_reward)",
        "docs": "docs/highway.md",
    }
    ds = TTCLatticeDataset(
        node_features=np.stack([p.features for p in pads]).astype(np.float32),
        next_state=np.stack([p.next_state for p in pads]).astype(np.int64),
        available=np.stack([p.available for p in pads]),
        terminal=np.stack([p.terminal for p in pads]),
        feature_names=list(FEATURE_NAMES),
        trajectories=trajectories,
        traj_map=np.arange(len(rows), dtype=np.int64),
        actions=actions,
        true_reward=np.stack([p.env_reward for p in pads]).astype(np.float32),
        action_names=list(ACTION_NAMES),
        extras=extras,
        map_group=np.asarray(extras["episode"], dtype=np.int64),  # split by episode, not by decision
        meta=meta,
    )
    return ds, summary


def settings_from_cfg(cfg: DictConfig) -> HighwaySettings:
    """HighwaySettings from the Hydra config (env_id, env_config, horizon_s, time_quantization)."""
    env_config = OmegaConf.to_container(cfg.env_config, resolve=True) if cfg.env_config else {}
    return HighwaySettings(
        env_id=str(cfg.env_id),
        config=dict(env_config),  # type: ignore[arg-type]
        horizon_s=float(cfg.horizon_s),
        time_quantization=None if cfg.time_quantization is None else float(cfg.time_quantization),
        max_steps=None if cfg.max_steps is None else int(cfg.max_steps),
    )


@hydra.main(version_base="1.3", config_path="../conf", config_name="collect_highway")
def main(cfg: DictConfig) -> None:
    """Collect, save to ``cfg.output`` (relative to where the command ran), write a summary."""
    out_dir = HydraConfig.get().runtime.output_dir
    settings = settings_from_cfg(cfg)
    ds, summary = collect(settings, int(cfg.episodes), int(cfg.seed), bool(cfg.keep_crashed))
    path = to_absolute_path(str(cfg.output))
    ds.save(path)
    summary["output"] = path
    summary["bytes"] = os.path.getsize(path)
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(
        f"{summary['decisions']} decisions from {summary['kept_episodes']} episodes "
        f"({summary['crashes']} of {summary['episodes']} crashed) -> {path} "
        f"({summary['bytes'] / 1e6:.2f} MB, {summary['wall_s']:.0f} s)"
    )


if __name__ == "__main__":
    main()
