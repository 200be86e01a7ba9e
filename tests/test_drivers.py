"""highway-env's driver models as experts: the decision -> meta-action mapping, the traffic
features, deterministic collection and the dataset (deep_irl.envs.drivers / traffic / demos)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

pytest.importorskip("highway_env")

from highway_env.vehicle.kinematics import Vehicle  # noqa: E402

from deep_irl.envs import EXPERT_SETTINGS, build_lattice, make_env  # noqa: E402
from deep_irl.envs.demos import (  # noqa: E402
    DRIVER_TARGET_SPEEDS,
    collect_style,
    drive_style,
    relabel_speed_layers,
    style_settings,
    target_speeds_of,
)
from deep_irl.envs.drivers import (  # noqa: E402
    EgoSnapshot,
    MappedDecision,
    install_driver,
    meta_action,
)
from deep_irl.envs.highway import DRIVER_FEATURE_NAMES, FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER  # noqa: E402
from deep_irl.envs.traffic import HEADWAY_MAX_S  # noqa: E402

F = {name: k for k, name in enumerate(DRIVER_FEATURE_NAMES)}


def snap(lane: int = 1, target: int = 1, layer: int = 2) -> EgoSnapshot:
    return EgoSnapshot(lane=lane, target_lane=target, speed_index=layer)


# ---------------------------------------------------------------------- the mapping, by rule
def test_mapping_rules():
    assert meta_action(snap(), snap(target=0)) == MappedDecision(LANE_LEFT)
    assert meta_action(snap(), snap(target=2)) == MappedDecision(LANE_RIGHT)
    # speed: the change of the lattice speed layer over the step, not of the speed inside a layer
    assert meta_action(snap(), snap(layer=3)) == MappedDecision(FASTER)
    assert meta_action(snap(), snap(layer=1)) == MappedDecision(SLOWER)
    assert meta_action(snap(), snap(layer=2)) == MappedDecision(IDLE)
    # lane change and a change of layer in one step: the lane change wins, flagged ambiguous
    assert meta_action(snap(), snap(target=0, layer=1)) == MappedDecision(LANE_LEFT, ambiguous=True)
    # FASTER at the lattice's top speed is not available there: IDLE, flagged
    av = np.array([True, True, True, False, True])
    assert meta_action(snap(), snap(layer=3), av) == MappedDecision(IDLE, unavailable=True)


# ---------------------------------------------------------------------- the mapping, on scenes
def scene(ahead: list[tuple[float, float]], lane: int = 1, lane_change: bool = True):
    """highway-fast with the IDM driver as ego (25 m/s, lane ``lane``) and vehicles (gap m, speed
    m/s) ahead of it in its lane, nothing else on the road."""
    cfg = {**dict(EXPERT_SETTINGS.config), "initial_lane_id": lane}
    env = make_env(EXPERT_SETTINGS.replace(config=cfg))
    env.reset(seed=0)
    u = env.unwrapped
    u.road.vehicles = [u.vehicle]
    ego = install_driver(env, "idm")
    ego.enable_lane_change = lane_change
    ln = u.road.network.get_lane(ego.lane_index)
    s0 = ln.local_coordinates(ego.position)[0]
    for gap, speed in ahead:
        u.road.vehicles.append(Vehicle(u.road, ln.position(s0 + gap, 0.0), ln.heading_at(s0 + gap), speed))
    return env


def mapped_step(env) -> MappedDecision:
    lat = build_lattice(env)
    before = EgoSnapshot.of(env)
    env.step(IDLE)  # ignored by the driver model
    return meta_action(before, EgoSnapshot.of(env), lat.available[lat.root])


def test_free_road_accelerates_to_faster():
    """25 -> 30 m/s desired: IDM accelerates, IDLE while inside the 25 m/s layer, FASTER in the step
    that takes it past 27.5 m/s (the layer rule), and never SLOWER."""
    env = scene([])
    acts = [mapped_step(env).action for _ in range(3)]
    assert acts[0] == IDLE and FASTER in acts and SLOWER not in acts, acts
    env.close()


def test_slow_leader_without_lane_change_is_slower():
    env = scene([(20.0, 15.0)], lane_change=False)
    assert mapped_step(env).action == SLOWER
    env.close()


def test_slow_leader_with_free_neighbour_lanes_is_a_lane_change():
    env = scene([(25.0, 15.0)])
    acts = [mapped_step(env).action for _ in range(2)]
    assert LANE_LEFT in acts or LANE_RIGHT in acts
    env.close()


def test_driver_ignores_the_step_action():
    a, b = scene([]), scene([])
    a.step(LANE_LEFT)
    b.step(SLOWER)
    np.testing.assert_allclose(a.unwrapped.vehicle.position, b.unwrapped.vehicle.position)
    a.close()
    b.close()


# ---------------------------------------------------------------------- traffic features
def test_traffic_features_of_a_leader():
    env = scene([(30.0, 20.0)])
    lat = build_lattice(env, traffic=True)
    assert lat.feature_names == DRIVER_FEATURE_NAMES and lat.features.shape == (90, len(DRIVER_FEATURE_NAMES))
    h, i = 1, 1  # 25 m/s, the ego's lane
    root = lat.encode(h, i, 0)
    gap = 30.0 - 5.0  # bumper to bumper (two 5 m vehicles)
    np.testing.assert_allclose(lat.features[root, F["headway"]], gap / 25.0 / HEADWAY_MAX_S, atol=1e-5)
    np.testing.assert_allclose(lat.features[root, F["closing_speed"]], 0.5, atol=1e-5)  # 5 m/s of 10
    assert (
        lat.features[root, F["lane_change"]] == 0 and lat.features[lat.encode(h, 0, 1), F["lane_change"]] == 1
    )
    # the empty left lane: free headway, no follower, speed at the (absent) flow
    left = lat.encode(h, 0, 0)
    assert lat.features[left, F["headway"]] == 1 and lat.features[left, F["rear_gap"]] == 1
    assert lat.features[left, F["flow_speed"]] == 0.5
    assert np.all((lat.features >= 0) & (lat.features <= 1))
    env.close()


# ---------------------------------------------------------------------- target speeds
def test_driver_settings_give_the_lattice_the_lower_target_speeds():
    """style_settings sets the ego's DiscreteMetaAction speeds: the lattice has one speed layer per
    target speed (V = 5 on 3 lanes: 150 nodes), and an installed driver model reads its speed
    index on that grid."""
    env = make_env(style_settings(1.5))
    env.reset(seed=0)
    lat = build_lattice(env, traffic=True)
    assert lat.shape == (5, 3, 10) and lat.n_states == 150
    np.testing.assert_array_equal(lat.speeds, DRIVER_TARGET_SPEEDS)
    ego = install_driver(env, "idm")
    np.testing.assert_array_equal(ego.target_speeds, DRIVER_TARGET_SPEEDS)
    ego.speed = 16.0
    assert ego.speed_index == 1  # nearest of 10/15/20/25/30
    env.close()
    assert target_speeds_of({}) == (20.0, 25.0, 30.0)  # highway-env's own default
    assert style_settings(1.0, target_speeds=None).config.get("action") is None


def test_config_mirrors_the_driver_target_speeds():
    from deep_irl.app.train import compose_config

    cfg = compose_config(["experiment=highway_drivers"])
    assert tuple(float(v) for v in cfg.data.target_speeds) == DRIVER_TARGET_SPEEDS


def test_loader_refuses_a_dataset_with_other_target_speeds(tmp_path):
    from deep_irl.app.common import load_data
    from deep_irl.app.train import compose_config
    from deep_irl.data import DatasetError

    base = EXPERT_SETTINGS.replace(max_steps=2)
    ds, _ = collect_style("idm", [0.6], episodes=1, seed=0, base=base, target_speeds=None)
    assert ds.meta["target_speeds"] == [20.0, 25.0, 30.0]
    path = tmp_path / "highway_old.npz"
    ds.save(path)
    cfg = compose_config(["experiment=highway_drivers", f"data.path={path}", "data.densities=[0.6]"])
    with pytest.raises(
        DatasetError,
        match=r"highway_old\.npz.*\[20, 25, 30\].*deep-irl-collect target_speeds=\[10, 15, 20, 25, 30\]",
    ):
        load_data(cfg)
    cfg.data.target_speeds = [20, 25, 30]  # the fix for training on it as it is
    assert len(load_data(cfg)) == len(ds)


# ---------------------------------------------------------------------- collection
def test_collection_is_deterministic_per_seed():
    settings = style_settings(1.0).replace(max_steps=4)
    a_lat, a_rows, _ = drive_style("aggressive", settings, seed=7)
    b_lat, b_rows, _ = drive_style("aggressive", settings, seed=7)
    assert [r["action"] for r in a_rows] == [r["action"] for r in b_rows]
    for x, y in zip(a_lat, b_lat, strict=True):
        np.testing.assert_array_equal(x.features, y.features)


def test_collected_dataset_validates(tmp_path):
    base = EXPERT_SETTINGS.replace(max_steps=3)
    ds, summary = collect_style("defensive", [0.6, 1.5], episodes=1, seed=3, base=base, keep_crashed=True)
    ds.validate()
    assert ds.feature_names == list(DRIVER_FEATURE_NAMES)
    np.testing.assert_allclose(sorted(set(ds.extras["density"].tolist())), [0.6, 1.5], rtol=1e-6)
    assert ds.meta["seeds"] == [3] and ds.meta["densities"] == [0.6, 1.5]
    assert ds.meta["target_speeds"] == list(DRIVER_TARGET_SPEEDS) == summary["target_speeds"]
    assert ds.meta["env_config"]["action"]["target_speeds"] == list(DRIVER_TARGET_SPEEDS)
    assert set(ds.extras["grid_shape"][:, 0].tolist()) == {5}
    assert 0.0 <= summary["ambiguous_rate"] <= 1.0
    ds.save(tmp_path / "d.npz")
    type(ds).load(tmp_path / "d.npz").validate()


def test_relabelling_speed_layers_reproduces_the_collected_labels():
    """scripts/migrate_speed_labels.py's rule: from each root's speed layer and the next one's, the
    speed decisions of a fresh collection (labelled by the layer rule as it drove) come back
    exactly, from labels wiped to IDLE, for every decision but an episode's last."""
    base = EXPERT_SETTINGS.replace(max_steps=12)
    ds, _ = collect_style("aggressive", [0.6, 1.0], episodes=1, seed=5, base=base)
    assert ds.meta["speed_labels"] == "layer"
    truth = [int(a[0]) for a in ds.actions]
    speed_moves = [k for k, a in enumerate(truth) if a in (FASTER, SLOWER)]
    assert speed_moves, "the episodes should change speed layer at least once"
    for k, a in enumerate(truth):
        if a in (FASTER, SLOWER):
            ds.actions[k] = np.array([IDLE])
            ds.trajectories[k] = np.array(
                [ds.trajectories[k][0], ds.next_state[ds.traj_map[k]][ds.trajectories[k][0], IDLE]]
            )
    counts = relabel_speed_layers(ds)
    ds.validate()
    ep = np.asarray(ds.extras["episode"]) * 10 + np.asarray(ds.extras["density"] * 10).round().astype(int)
    last = np.r_[ep[1:] != ep[:-1], True]
    got = [int(a[0]) for a in ds.actions]
    assert [g for g, z in zip(got, last, strict=True) if not z] == [
        t for t, z in zip(truth, last, strict=True) if not z
    ]
    assert counts["kept_last"] == int(last.sum()) and counts["changed"] == sum(
        not last[k] for k in speed_moves
    )
    for k in range(len(ds.actions)):  # each path's second node is its action's successor
        m, root = ds.traj_map[k], ds.trajectories[k][0]
        if len(ds.trajectories[k]) > 1:
            assert ds.trajectories[k][1] == ds.next_state[m][root, got[k]]


# ---------------------------------------------------------------------- train + drive, end to end
def test_tiny_train_and_drive_end_to_end(tmp_path, capsys, caplog):
    """experiment=highway_drivers trains a few steps on the shipped IDM data, then deep-irl-eval
    drives it at an untrained density with another style's expert, set from the command line."""
    from hydra import compose, initialize_config_dir

    from deep_irl.app.common import CONF_DIR
    from deep_irl.app.evaluate import run_eval
    from deep_irl.app.train import compose_config, run

    cfg = compose_config(
        [
            "experiment=highway_drivers",
            "debug=fast",
            "data.max_maps=120",
            "trainer.steps=10",
            "trainer.batch_maps=16",
            "logger.enabled=false",
        ]
    )
    assert list(cfg.data.densities) == [0.6, 1.0]
    res = run(cfg, tmp_path / "run")
    assert res.metrics["test/nll"] < 1.61  # better than uniform over 5 actions
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        ecfg = compose(
            config_name="eval",
            overrides=[
                f"ckpt={tmp_path / 'run'}",
                "driving.episodes=1",
                "driving.max_steps=3",
                "driving.density=1.5",
                "driving.simulation_frequency=15",
                "driving.env_id=highway-fast-v0",
                "driving.style=aggressive",
                "driving.baselines=[expert,bc,speed_risk]",
                "driving.record=false",
            ],
        )
    with caplog.at_level(logging.INFO):
        metrics = run_eval(ecfg)
    progress = [r.getMessage() for r in caplog.records if r.getMessage().startswith("driving ")]
    # the preset's own driving block: greedy, with the fixed collision cost
    assert any("drives with choice=greedy, collision_cost=10" in r.getMessage() for r in caplog.records)
    for policy in ("learned", "expert", "bc", "speed_risk"):  # a progress line per policy while it drives
        assert any(m.startswith(f"driving {policy}: 1/1 episodes") for m in progress), progress
    assert {
        "driving/learned/crash_rate",
        "driving/expert/lane_changes_per_km",
        "driving/speed_risk/mean_speed",
        "driving/bc/crash_rate",
    } <= set(metrics)
    # the benchmark's measures, against the expert's own driving and decisions
    for policy in ("learned", "bc", "speed_risk"):
        assert 0.0 <= metrics[f"driving/{policy}/agreement"] <= 1.0
        assert metrics[f"driving/{policy}/lane_change_gap"] == abs(
            metrics[f"driving/{policy}/lane_changes_per_km"] - metrics["driving/expert/lane_changes_per_km"]
        )
        assert f"driving/{policy}/headway_w1" in metrics
    assert metrics["driving/expert/agreement"] == 1.0 and metrics["driving/expert/lane_change_gap"] == 0.0
    assert metrics["driving/expert/headway_w1"] in (0.0,) or math.isnan(metrics["driving/expert/headway_w1"])
    out = capsys.readouterr().out
    assert "written to" in out


def test_behaviour_cloning_picks_available_actions_and_fits_the_data():
    from deep_irl.app.common import resolve_path
    from deep_irl.data import load_dataset
    from deep_irl.training.bc import dataset_inputs, predict_actions, train_classifier

    ds = load_dataset(resolve_path("pkg://datasets/highway_idm.npz")).subset(range(200))
    model = train_classifier(ds, seed=0, steps=300)
    x, av, y = dataset_inputs(ds)
    pred = predict_actions(model, x, av)
    assert av[np.arange(len(pred)), pred].all()
    assert np.mean(pred == y) > np.mean(y == IDLE)  # better than the majority class (0.955 against 0.91)


def test_eval_drives_with_the_datasets_target_speeds():
    """deep-irl-eval builds the env from the dataset's meta.env_config, which records the action
    config: a reward learned on the 5-speed lattice is driven on the 5-speed lattice, with the
    collision rule of the data (meta.collisions)."""
    from omegaconf import OmegaConf

    from deep_irl.app.common import resolve_path
    from deep_irl.app.evaluate import driving_settings
    from deep_irl.data import load_dataset

    ds = load_dataset(resolve_path("pkg://datasets/highway_idm.npz"))
    assert ds.meta["target_speeds"] == list(DRIVER_TARGET_SPEEDS)
    d = OmegaConf.create({"density": 1.5, "env_id": None, "simulation_frequency": None, "max_steps": None})
    settings, style = driving_settings(d, ds)
    assert target_speeds_of(dict(settings.config)) == DRIVER_TARGET_SPEEDS and style == "idm"
    assert settings.config["vehicles_density"] == 1.5 and settings.traffic
    assert ds.meta["collisions"] == settings.collisions == "absorbing"  # planned as it was collected
    assert ds.meta["lane_changes"] == settings.lane_changes == "root"


# ---------------------------------------------------------------------- the collision rule
def dense_lattices(collisions: str):
    """The same dense scene (density 1.5, three FASTER steps) as a lattice under both rules."""
    from deep_irl.envs.highway import settings_lattice

    settings = style_settings(1.5, collisions=collisions)
    env = make_env(settings)
    env.reset(seed=100_002)
    for _ in range(3):
        env.step(FASTER)
    lat = settings_lattice(env, settings)
    env.close()
    return lat


def test_absorbing_collisions_keep_every_path_the_horizon_long():
    """Under ``absorbing`` a collision node before the last step loops on itself with IDLE only
    and is not terminal; everything else (features, other nodes, the root) is as ``terminal``; and
    so a constant added to the reward changes no root decision, which under ``terminal`` it does
    (a negative reward makes an early collision the best way out)."""
    from deep_irl.envs.policies import plan_root

    a, b = dense_lattices("absorbing"), dense_lattices("terminal")
    T = a.horizon
    coll = (a.grid == 1).reshape(-1)
    last = np.arange(a.n_states) % T == T - 1
    absorbed = coll & ~last
    absorbed[a.root] = False
    assert absorbed.sum() > 0, "the scene must predict collisions"
    nodes = np.flatnonzero(absorbed)
    np.testing.assert_array_equal(a.next_state[nodes], np.repeat(nodes[:, None], 5, axis=1))
    assert np.all(a.available[nodes] == np.eye(5, dtype=bool)[IDLE])
    assert not a.terminal[nodes].any() and b.terminal[nodes].all()
    np.testing.assert_array_equal(a.terminal[~absorbed], b.terminal[~absorbed])
    np.testing.assert_array_equal(a.next_state[~absorbed], b.next_state[~absorbed])
    np.testing.assert_array_equal(a.features, b.features)
    r = np.random.default_rng(0).normal(size=a.n_states)
    for shift in (-5.0, 5.0):
        q0, q1 = plan_root(a, r).q, plan_root(a, r + shift).q
        ok = np.isfinite(q0)
        np.testing.assert_allclose(q1[ok] - q0[ok], shift * T)  # every path: T nodes
    # under the terminal rule a uniformly negative reward prefers the action that crashes soonest
    qt = plan_root(b, -np.ones(b.n_states)).q
    qa = plan_root(a, -np.ones(a.n_states)).q
    assert np.ptp(qt[np.isfinite(qt)]) > 0 and np.ptp(qa[np.isfinite(qa)]) == 0


def test_unknown_collision_rule_is_refused():
    with pytest.raises(ValueError, match="unknown collision rule 'crash'.*terminal, absorbing"):
        style_settings(1.0, collisions="crash")


# ---------------------------------------------------------------------- the lane-change rule
def test_root_lane_changes_only_remove_later_lane_changes_and_leave_the_driver_alone():
    """Under ``lane_changes="root"`` a lattice path changes lane at the root only: the lattice is
    the ``any`` one with LANE_LEFT / LANE_RIGHT removed at j > 0 (features, transitions, terminal
    and the root's actions unchanged), and a driver model, which never plans on the lattice, makes
    the same decisions (so its data differ by availability only)."""
    from deep_irl.envs.highway import LANE_CHANGE_RULES

    assert LANE_CHANGE_RULES == ("any", "root")
    runs = {}
    for rule in LANE_CHANGE_RULES:
        settings = style_settings(1.0, lane_changes=rule).replace(max_steps=3)
        runs[rule] = drive_style("idm", settings, seed=5)
    (lat_any, rows_any, _), (lat_root, rows_root, _) = runs["any"], runs["root"]
    assert [r["action"] for r in rows_any] == [r["action"] for r in rows_root]
    for a, b in zip(lat_any, lat_root, strict=True):
        np.testing.assert_array_equal(a.features, b.features)
        np.testing.assert_array_equal(a.next_state, b.next_state)
        np.testing.assert_array_equal(a.terminal, b.terminal)
        later = np.arange(a.n_states) % a.horizon > 0
        lanes = [LANE_LEFT, LANE_RIGHT]
        assert not b.available[later][:, lanes].any() and a.available[later][:, lanes].any()
        keep = np.ones_like(a.available)
        keep[np.ix_(later, lanes)] = False
        np.testing.assert_array_equal(a.available & keep, b.available)
    with pytest.raises(ValueError, match="unknown lane-change rule 'never'.*any, root"):
        style_settings(1.0, lane_changes="never")


@pytest.mark.parametrize(
    "key, driver_rule, other",
    [("collisions", "absorbing", "terminal"), ("lane_changes", "root", "any")],
)
def test_loader_refuses_a_dataset_with_another_lattice_rule(tmp_path, key, driver_rule, other):
    """data.collisions / data.lane_changes mirror the drivers' constants; a file collected under
    the other rule is refused, naming the file, the rule and the fix, and loads once the config
    says its rule."""
    from deep_irl.app.common import load_data
    from deep_irl.app.train import compose_config
    from deep_irl.data import DatasetError
    from deep_irl.envs import demos

    constant = {"collisions": demos.DRIVER_COLLISIONS, "lane_changes": demos.DRIVER_LANE_CHANGES}[key]
    assert compose_config(["experiment=highway_drivers"]).data[key] == constant == driver_rule
    base = EXPERT_SETTINGS.replace(max_steps=2)
    ds, summary = collect_style("idm", [0.6], episodes=1, seed=0, base=base, **{key: other})
    assert ds.meta[key] == summary[key] == other
    path = tmp_path / f"highway_{other}.npz"
    ds.save(path)
    cfg = compose_config(["experiment=highway_drivers", f"data.path={path}", "data.densities=[0.6]"])
    with pytest.raises(
        DatasetError, match=rf"highway_{other}\.npz.*{key}={other}.*deep-irl-collect {key}={driver_rule}"
    ):
        load_data(cfg)
    cfg.data[key] = other
    assert len(load_data(cfg)) == len(ds)


def test_loader_refuses_a_driver_dataset_with_threshold_speed_labels(tmp_path):
    """data.speed_labels mirrors drivers.SPEED_LABELS; a file from before meta.speed_labels (the
    +/- 1 m/s threshold rule) is refused with the file, the rule and the fix, and loads once the
    config says its rule; the shipped files carry the layer labels."""
    from deep_irl.app.common import load_data
    from deep_irl.app.train import compose_config
    from deep_irl.data import DatasetError
    from deep_irl.envs.drivers import SPEED_LABELS

    assert compose_config(["experiment=highway_drivers"]).data.speed_labels == SPEED_LABELS == "layer"
    ds, _ = collect_style("idm", [0.6], episodes=1, seed=0, base=EXPERT_SETTINGS.replace(max_steps=2))
    ds.meta = {k: v for k, v in ds.meta.items() if k != "speed_labels"}
    path = tmp_path / "highway_old_labels.npz"
    ds.save(path)
    cfg = compose_config(["experiment=highway_drivers", f"data.path={path}", "data.densities=[0.6]"])
    with pytest.raises(
        DatasetError, match=r"highway_old_labels\.npz.*'threshold'.*deep-irl-collect style=idm"
    ):
        load_data(cfg)
    cfg.data.speed_labels = "threshold"
    assert len(load_data(cfg)) == len(ds)
    shipped = compose_config(["experiment=highway_drivers", "data.style=defensive"])
    assert load_data(shipped).meta["speed_labels"] == "layer"


def test_learned_driving_settings_come_from_the_command_then_the_run():
    from omegaconf import OmegaConf

    from deep_irl.app.evaluate import learned_driving

    run = OmegaConf.create({"driving": {"choice": "sample", "collision_cost": 10.0, "temperature": 0.5}})
    unset = OmegaConf.create({"choice": None, "collision_cost": None, "temperature": None})
    assert learned_driving(unset, run) == {"choice": "sample", "collision_cost": 10.0, "temperature": 0.5}
    given = OmegaConf.create({"choice": "greedy", "collision_cost": 0, "temperature": 2})
    assert learned_driving(given, run) == {"choice": "greedy", "collision_cost": 0.0, "temperature": 2.0}
    before = {"choice": "greedy", "collision_cost": 0.0, "temperature": 1.0}
    assert learned_driving(unset, OmegaConf.create({})) == before  # runs from before the block
    old_run = OmegaConf.create({"driving": {"choice": "greedy", "collision_cost": 10.0}})
    assert learned_driving(unset, old_run)["temperature"] == 1.0  # runs from before the temperature


def test_eval_refuses_a_bad_driving_choice_or_cost():
    from deep_irl.app.config import EVAL_RULES

    assert EVAL_RULES["driving.choice"]("argmax") and EVAL_RULES["driving.choice"]("sample") is None
    assert EVAL_RULES["driving.collision_cost"](-1.0) and EVAL_RULES["driving.collision_cost"](None) is None
    assert EVAL_RULES["driving.temperature"](0.0) and EVAL_RULES["driving.temperature"](-1.0)
    assert EVAL_RULES["driving.temperature"](0.5) is None and EVAL_RULES["driving.temperature"](None) is None


def test_caution_baseline_plans_with_minus_risk_only():
    from deep_irl.envs.policies import TTCPlanner
    from deep_irl.eval.driving import baseline_policy, caution_reward

    f = np.random.default_rng(0).random((6, len(DRIVER_FEATURE_NAMES)))
    np.testing.assert_array_equal(caution_reward(DRIVER_FEATURE_NAMES)(f), -f[:, F["risk"]])
    policy = baseline_policy("caution", style_settings(1.0))
    assert isinstance(policy, TTCPlanner)
    env = make_env(style_settings(1.0))
    try:
        env.reset(seed=0)
        assert 0 <= policy(env) < 5
    finally:
        env.close()
    with pytest.raises(ValueError, match="caution"):
        baseline_policy("cautious", style_settings(1.0))
