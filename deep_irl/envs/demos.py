"""Demonstrations of a driving style on the TTC lattice, as a ``TTCLatticeDataset`` (docs/highway.md).

Each policy step of an episode becomes one lattice: the lattice built at that step (with the
traffic features), the decision as nodes [root, next_state[root, a]] with actions [a] ([root] when
the lattice marks the root terminal). For a driver model (deep_irl.envs.drivers) the decision is
read off what the vehicle did until the next policy step (:func:`~deep_irl.envs.drivers.meta_action`);
for ``vi`` it is the lattice planner's own choice. Crashed episodes are dropped unless
``keep_crashed``. Episode k at density d uses ``env.reset(seed=seeds[k])``; the seeds and
densities are listed in ``meta``. Collection is deterministic for given seeds.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from deep_irl.data import TTCLatticeDataset
from deep_irl.envs.drivers import (
    DRIVER_MODELS,
    SPEED_LABELS,
    STYLES,
    EgoSnapshot,
    driver_class,
    install_driver,
    meta_action,
)
from deep_irl.envs.highway import (
    ACTION_NAMES,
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
from deep_irl.envs.policies import ego_facts, expert_policy

TRAIN_SEEDS_START = 0
"""Training episodes use seeds 0, 1, ... at every density."""
EVAL_SEEDS_START = 100_000
"""Evaluation episodes use seeds 100000, 100001, ...: disjoint from every training seed."""

DRIVER_TARGET_SPEEDS: tuple[float, ...] = (10.0, 15.0, 20.0, 25.0, 30.0)
"""m/s: the ego's ``DiscreteMetaAction`` target speeds in the drivers' experiment, and so the
lattice's speed layers (V = 5, 150 nodes on 3 lanes). The single source of the setting: collection
(``deep-irl-collect``) and driving (:func:`style_settings`) use it, the datasets record it
(``meta.target_speeds``) and ``data.target_speeds`` of conf/data/highway_drivers.yaml mirrors it
(the loader refuses a file whose speeds differ). Why not highway-fast's 20/25/30: in dense traffic
(density 1.5) the drivers spend 65-70% of their time below 19.5 m/s, which a lattice that cannot
target less than 20 m/s cannot follow (docs/highway_results.md)."""

DRIVER_COLLISIONS = "absorbing"
"""The collision rule of the drivers' experiment (deep_irl.envs.highway.COLLISION_RULES): a
predicted collision absorbs the path until the horizon, so a learned reward cannot prefer one to
paying its ordinary nodes. Recorded as ``meta.collisions``; ``data.collisions`` of
conf/data/highway_drivers.yaml mirrors it (the loader refuses a file collected otherwise)."""

DRIVER_LANE_CHANGES = "root"
"""The lane-change rule of the drivers' experiment (deep_irl.envs.highway.LANE_CHANGE_RULES): a
lattice path changes lane at the root only. Recorded as ``meta.lane_changes``;
``data.lane_changes`` of conf/data/highway_drivers.yaml mirrors it."""

HIGHWAY_DEFAULT_TARGET_SPEEDS: tuple[float, ...] = (20.0, 25.0, 30.0)
"""m/s: highway-env's own ``DiscreteMetaAction`` default (a config without ``action.target_speeds``)."""


def target_speeds_of(config: dict) -> tuple[float, ...]:
    """The ego's target speeds an env config sets (``action.target_speeds``; highway-env's default
    20/25/30 when it sets none)."""
    speeds = (config.get("action") or {}).get("target_speeds")
    return HIGHWAY_DEFAULT_TARGET_SPEEDS if speeds is None else tuple(float(v) for v in speeds)


def style_settings(
    density: float,
    base: HighwaySettings = EXPERT_SETTINGS,
    target_speeds: Sequence[float] | None = DRIVER_TARGET_SPEEDS,
    collisions: str = DRIVER_COLLISIONS,
    lane_changes: str = DRIVER_LANE_CHANGES,
    traffic: bool = True,
) -> HighwaySettings:
    """``base`` at ``vehicles_density = density``, with the traffic features on (``traffic``), the
    ego's meta-actions tracking ``target_speeds`` (``action: {type: DiscreteMetaAction,
    target_speeds}``; None: ``base``'s own action config) and the lattice's ``collisions`` and
    ``lane_changes`` rules."""
    config = {**dict(base.config), "vehicles_density": float(density)}
    if target_speeds is not None:
        config["action"] = {"type": "DiscreteMetaAction", "target_speeds": [float(v) for v in target_speeds]}
    return base.replace(config=config, traffic=traffic, collisions=collisions, lane_changes=lane_changes)


def drive_style(
    style: str, settings: HighwaySettings, seed: int, max_steps: int | None = None
) -> tuple[list[TTCLattice], list[dict[str, Any]], bool]:
    """One episode of ``style`` from ``env.reset(seed=seed)``: (lattices, rows, crashed)."""
    from deep_irl.envs.highway import make_env

    if style not in STYLES:
        raise ValueError(f"unknown driver style {style!r}: expected one of {', '.join(STYLES)}")
    env = make_env(settings)
    cap = settings.max_steps if max_steps is None else max_steps
    planner = expert_policy(settings) if style == "vi" else None
    lattices: list[TTCLattice] = []
    rows: list[dict[str, Any]] = []
    crashed = False
    try:
        env.reset(seed=seed)
        if style in DRIVER_MODELS:
            install_driver(env, style)
        while True:
            speed, _, _ = ego_facts(env)
            before = EgoSnapshot.of(env)
            if planner is not None:
                dec = planner.decide(env)
                lat, action = dec.lattice, dec.action
            else:
                lat = settings_lattice(env, settings)
                action = IDLE  # ignored by the driver model
            _, r, terminated, truncated, info = env.step(action)
            crashed = bool(info.get("crashed", env.unwrapped.vehicle.crashed))
            if planner is None:
                mapped = meta_action(before, EgoSnapshot.of(env), lat.available[lat.root])
            else:
                mapped = None
            h, i, _ = lat.root_state
            lattices.append(lat)
            rows.append(
                {
                    "step": len(rows),
                    "speed": speed,
                    "speed_index": h,
                    "lane": i,
                    "reward": float(r),
                    "root": lat.root,
                    "action": action if mapped is None else mapped.action,
                    "ambiguous": False if mapped is None else mapped.ambiguous,
                    "unavailable": False if mapped is None else mapped.unavailable,
                    "root_terminal": bool(lat.terminal[lat.root]),
                }
            )
            if terminated or truncated or (cap is not None and len(rows) >= cap):
                break
    finally:
        env.close()
    return lattices, rows, crashed


def collect_style(
    style: str,
    densities: Sequence[float],
    episodes: int,
    seed: int = TRAIN_SEEDS_START,
    base: HighwaySettings = EXPERT_SETTINGS,
    keep_crashed: bool = False,
    progress: Callable[[str], None] | None = None,
    target_speeds: Sequence[float] | None = DRIVER_TARGET_SPEEDS,
    collisions: str = DRIVER_COLLISIONS,
    lane_changes: str = DRIVER_LANE_CHANGES,
    traffic: bool = True,
) -> tuple[TTCLatticeDataset, dict]:
    """``episodes`` episodes of ``style`` at each density (seeds seed .. seed + episodes - 1), the
    ego tracking ``target_speeds`` on lattices with the ``collisions`` and ``lane_changes`` rules
    and, with ``traffic``, the traffic node features (:func:`style_settings`; recorded as
    ``meta.target_speeds``, ``meta.collisions``, ``meta.lane_changes`` and ``meta.traffic``).

    Returns the dataset (``extras``: episode, seed, density, step, speed, speed_index, lane,
    crashed, reward, root, root_terminal, ambiguous, unavailable, n_real, grid_shape) and a
    summary (crashes per density, the mapping's ambiguity and unavailability rates, wall time)."""
    t0 = time.perf_counter()
    lattices: list[TTCLattice] = []
    rows: list[dict[str, Any]] = []
    crashed_eps: dict[str, list[int]] = {}
    n_ep = 0
    for d in densities:
        settings = style_settings(d, base, target_speeds, collisions, lane_changes, traffic)
        crashed_eps[str(float(d))] = []
        for k in range(episodes):
            s = seed + k
            lats, ep_rows, crashed = drive_style(style, settings, s)
            if crashed:
                crashed_eps[str(float(d))].append(s)
            if not crashed or keep_crashed:
                for row in ep_rows:
                    row.update(episode=n_ep, seed=s, density=float(d), crashed=crashed)
                lattices.extend(lats)
                rows.extend(ep_rows)
            n_ep += 1
            if progress is not None:
                progress(
                    f"{style} density {d}: episode {k + 1}/{episodes}, {len(rows)} decisions, "
                    f"{time.perf_counter() - t0:.0f} s"
                )
    if not rows:
        raise RuntimeError(f"{style}: no decisions kept: every episode crashed (keep_crashed=False)")
    ds = to_dataset(lattices, rows)
    import highway_env

    env_config = dict(base.config)  # its vehicles_density; each decision's own is extras.density
    if target_speeds is not None:
        env_config["action"] = style_settings(densities[0], base, target_speeds).config["action"]

    actions = np.array([r["action"] for r in rows])
    summary = {
        "style": style,
        "decisions": len(rows),
        "episodes_per_density": episodes,
        "crashed_seeds": crashed_eps,
        "ambiguous_rate": float(np.mean([r["ambiguous"] for r in rows])),
        "unavailable_rate": float(np.mean([r["unavailable"] for r in rows])),
        "action_share": {n: float(np.mean(actions == a)) for a, n in enumerate(ACTION_NAMES)},
        "target_speeds": list(target_speeds_of(env_config)),
        "collisions": collisions,
        "lane_changes": lane_changes,
        "wall_s": time.perf_counter() - t0,
    }
    ds.meta = {
        "generator": "deep_irl.envs.demos.collect_style (deep-irl-collect)",
        "highway_env_version": getattr(highway_env, "__version__", "unknown"),
        "style": style,
        "driver_model": DRIVER_MODELS.get(style, "deep_irl lattice value iteration (expert_policy)"),
        "env_id": base.env_id,
        "env_config": env_config,
        "target_speeds": list(target_speeds_of(env_config)),
        "collisions": collisions,
        "lane_changes": lane_changes,
        "traffic": bool(traffic),
        "densities": [float(d) for d in densities],
        "seeds": list(range(seed, seed + episodes)),
        "seeds_note": "every density uses these seeds; evaluation seeds start at "
        f"{EVAL_SEEDS_START} (deep_irl.envs.demos.EVAL_SEEDS_START), disjoint from them",
        "horizon_s": base.horizon_s,
        "keep_crashed": keep_crashed,
        "crashed_seeds": crashed_eps,
        "mapping": "deep_irl.envs.drivers.meta_action (docs/highway.md)",
        "speed_labels": SPEED_LABELS if style in DRIVER_MODELS else "planner",
        "ambiguous_rate": summary["ambiguous_rate"],
        "unavailable_rate": summary["unavailable_rate"],
        "docs": "docs/highway.md",
    }
    return ds, summary


def to_dataset(lattices: Sequence[TTCLattice], rows: Sequence[dict[str, Any]]) -> TTCLatticeDataset:
    """Lattices and their decision rows as one ``TTCLatticeDataset`` (split by ``episode``)."""
    S = max(lat.n_states for lat in lattices)
    pads = [lat.padded(S) for lat in lattices]
    trajectories, actions = [], []
    for lat, row in zip(lattices, rows, strict=True):
        a = int(row["action"])
        if lat.terminal[lat.root]:
            trajectories.append(np.array([lat.root], dtype=np.int64))
        else:
            trajectories.append(np.array([lat.root, lat.next_state[lat.root, a]], dtype=np.int64))
        actions.append(np.array([a], dtype=np.int64))
    col = {k: [r[k] for r in rows] for k in rows[0]}
    dtypes = {"speed": np.float32, "reward": np.float32, "density": np.float32}
    bools = {"crashed", "root_terminal", "ambiguous", "unavailable"}
    extras = {
        k: np.asarray(col[k], dtype=bool if k in bools else dtypes.get(k, np.int64))
        for k in (
            "episode",
            "seed",
            "density",
            "step",
            "speed",
            "speed_index",
            "lane",
            "crashed",
            "reward",
            "root",
            "root_terminal",
            "ambiguous",
            "unavailable",
        )
        if k in col
    }
    extras["n_real"] = np.array([lat.n_real for lat in lattices], dtype=np.int64)
    extras["grid_shape"] = np.array([lat.shape for lat in lattices], dtype=np.int64)
    return TTCLatticeDataset(
        node_features=np.stack([p.features for p in pads]).astype(np.float32),
        next_state=np.stack([p.next_state for p in pads]).astype(np.int64),
        available=np.stack([p.available for p in pads]),
        terminal=np.stack([p.terminal for p in pads]),
        feature_names=list(lattices[0].feature_names),
        trajectories=trajectories,
        traj_map=np.arange(len(rows), dtype=np.int64),
        actions=actions,
        true_reward=np.stack([p.env_reward for p in pads]).astype(np.float32),
        action_names=list(ACTION_NAMES),
        extras=extras,
        map_group=np.asarray(extras["episode"], dtype=np.int64),
    )


class RecordingExpert:
    """A style's expert as a policy for :func:`deep_irl.eval.driving.drive_policy` that also records
    its decisions on the lattice (``lattices``, ``actions``): the expert's states, on which the
    other policies' action agreement is measured. ``settings`` must be the evaluation's."""

    def __init__(self, style: str, settings: HighwaySettings) -> None:
        if style not in STYLES:
            raise ValueError(f"unknown driver style {style!r}: expected one of {', '.join(STYLES)}")
        self.style, self.settings = style, settings
        self.planner = expert_policy(settings) if style == "vi" else None
        self.lattices: list[TTCLattice] = []
        self.actions: list[int] = []
        self._pending: tuple[TTCLattice, EgoSnapshot] | None = None

    def __call__(self, env: Any) -> int:
        if self.planner is not None:
            dec = self.planner.decide(env)
            self.lattices.append(dec.lattice)
            self.actions.append(dec.action)
            return dec.action
        if not isinstance(env.unwrapped.vehicle, driver_class(self.style)):
            install_driver(env, self.style)
        s = self.settings
        self._pending = (
            settings_lattice(env, s),
            EgoSnapshot.of(env),
        )
        return IDLE

    def after_step(self, env: Any) -> None:
        if self._pending is None:
            return
        lat, before = self._pending
        self._pending = None
        self.lattices.append(lat)
        self.actions.append(meta_action(before, EgoSnapshot.of(env), lat.available[lat.root]).action)


def relabel_speed_layers(ds: TTCLatticeDataset) -> dict[str, int]:
    """Relabel a driver-model dataset labelled under the earlier speed rule (a forward-speed change
    of +/- 1 m/s per step) by the layer rule of :func:`~deep_irl.envs.drivers.meta_action`, in
    place, without driving again: a decision that is not a lane change becomes FASTER / SLOWER /
    IDLE by the change of speed layer from its lattice's root to the next decision's root in the
    same episode (``extras.speed_index``), which is the ego's layer after the step; a lane change
    keeps its label (its ``ambiguous`` flag is recomputed). An episode's last decision has no next
    root and keeps its label. Returns counts: ``changed``, ``kept_last`` (last decisions kept),
    ``unavailable`` (a layer move the root does not offer, labelled IDLE)."""
    ex = ds.extras
    episode = np.asarray(ex["episode"])
    density = np.asarray(ex["density"])
    layer = np.asarray(ex["speed_index"])
    counts = {"changed": 0, "kept_last": 0, "unavailable": 0}
    amb = np.asarray(ex.get("ambiguous", np.zeros(len(ds.actions), bool))).copy()
    for k in range(len(ds.actions)):
        last = k + 1 >= len(ds.actions) or episode[k + 1] != episode[k] or density[k + 1] != density[k]
        if last:
            counts["kept_last"] += 1
            continue
        d_layer = int(layer[k + 1]) - int(layer[k])
        old = int(ds.actions[k][0])
        if old in (LANE_LEFT, LANE_RIGHT):
            amb[k] = d_layer != 0
            continue
        new = FASTER if d_layer > 0 else SLOWER if d_layer < 0 else IDLE
        m, root = int(ds.traj_map[k]), int(ds.trajectories[k][0])
        if not ds.available[m][root, new]:
            new = IDLE
            counts["unavailable"] += 1
        amb[k] = False
        if new != old:
            counts["changed"] += 1
            ds.actions[k] = np.array([new], dtype=np.int64)
            if len(ds.trajectories[k]) > 1:
                ds.trajectories[k] = np.array([root, ds.next_state[m][root, new]], dtype=np.int64)
    if "ambiguous" in ex:
        ex["ambiguous"] = amb
    ds.meta = {**dict(ds.meta or {}), "speed_labels": SPEED_LABELS}
    return counts
