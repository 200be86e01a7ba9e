"""highway-env's TTC lattice, its expert, collection and closed-loop evaluation (deep_irl.envs)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

pytest.importorskip("highway_env")

from highway_env.envs.common.finite_mdp import compute_ttc_grid, transition_model  # noqa: E402
from highway_env.vehicle.kinematics import Vehicle  # noqa: E402

from deep_irl.data import TTCLatticeDataset  # noqa: E402
from deep_irl.envs import (  # noqa: E402
    ACTION_NAMES,
    EXPERT_SETTINGS,
    FEATURE_NAMES,
    HighwaySettings,
    RandomPolicy,
    TTCPlanner,
    build_lattice,
    expert_policy,
    idle_policy,
    lattices_to_mdp,
    make_env,
    plan_root,
)
from deep_irl.envs.highway import FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER  # noqa: E402
from deep_irl.eval.driving import drive_policy, merge_drives, record_episode  # noqa: E402
from deep_irl.planning import value_iteration  # noqa: E402

F = {name: k for k, name in enumerate(FEATURE_NAMES)}


def scene(ahead: list[tuple[float, float]], lane: int = 1, config: dict | None = None, seed: int = 0):
    """highway-fast with only the ego (25 m/s, lane ``lane``) and vehicles (gap m, speed m/s) ahead
    of it in its lane."""
    cfg = dict(EXPERT_SETTINGS.config)
    cfg.update({"initial_lane_id": lane, **(config or {})})
    env = make_env(EXPERT_SETTINGS.replace(config=cfg))
    env.reset(seed=seed)
    u = env.unwrapped
    ego = u.vehicle
    u.road.vehicles = [ego]
    ln = u.road.network.get_lane(ego.lane_index)
    s0 = ln.local_coordinates(ego.position)[0]
    for gap, speed in ahead:
        u.road.vehicles.append(Vehicle(u.road, ln.position(s0 + gap, 0.0), ln.heading_at(s0 + gap), speed))
    assert ego.speed == 25.0 and ego.speed_index == 1 and ego.lane_index[2] == lane
    return env


@pytest.fixture(scope="module")
def fast_env():
    env = make_env(EXPERT_SETTINGS)
    env.reset(seed=3)
    yield env
    env.close()


# ---------------------------------------------------------------------- lattice structure
def test_state_counts_3_and_4_lanes(fast_env):
    lat = build_lattice(fast_env)
    assert lat.shape == (3, 3, 10) and lat.n_states == 90 and lat.n_real == 90
    env4 = make_env(HighwaySettings(env_id="highway-fast-v0", config={"lanes_count": 4}))
    env4.reset(seed=0)
    assert build_lattice(env4).n_states == 120
    env4.close()


def test_grid_and_root_mirror_highway_env(fast_env):
    u = fast_env.unwrapped
    lat = build_lattice(fast_env)
    np.testing.assert_array_equal(lat.grid, compute_ttc_grid(u, 1.0, 10.0))
    assert lat.root_state == (u.vehicle.speed_index, u.vehicle.lane_index[2], 0)
    assert set(lat.root_actions().tolist()) == set(u.action_type.get_available_actions())


def test_checked_grid_copy_equals_highway_env(fast_env):
    from deep_irl.envs.highway import _ttc_grid_checked

    u = fast_env.unwrapped
    for dt in (1.0, 0.5):
        np.testing.assert_array_equal(_ttc_grid_checked(u, dt, 10.0), compute_ttc_grid(u, dt, 10.0))


def test_transitions_match_transition_model(fast_env):
    lat = build_lattice(fast_env)
    grid = lat.grid
    for h, i, j in [(0, 0, 0), (1, 1, 0), (2, 2, 0), (1, 0, 4), (2, 1, 8), (0, 2, 9)]:
        s = lat.encode(h, i, j)
        for a in range(5):
            ref = transition_model(np.array([h]), np.array([i]), np.array([j]), np.array([a]), grid)
            assert lat.next_state[s, a] == int(ref[0]), (h, i, j, ACTION_NAMES[a])
    # hand-checked: from (1, 1, 0) every action does what its name says, one step later
    s = lat.encode(1, 1, 0)
    want = {
        LANE_LEFT: (1, 0, 1),
        IDLE: (1, 1, 1),
        LANE_RIGHT: (1, 2, 1),
        FASTER: (2, 1, 1),
        SLOWER: (0, 1, 1),
    }
    for a, hij in want.items():
        assert tuple(int(x) for x in lat.decode(lat.next_state[s, a])) == hij
    # speed changes only act at j = 0 (later they are IDLE and unavailable)
    s = lat.encode(1, 1, 3)
    assert lat.next_state[s, FASTER] == lat.next_state[s, IDLE] == lat.encode(1, 1, 4)
    assert lat.available[s].tolist() == [True, True, True, False, False]
    # no lane change off the road
    assert not lat.available[lat.encode(1, 0, 3), LANE_LEFT]
    assert not lat.available[lat.encode(1, 2, 3), LANE_RIGHT]
    assert not lat.available[lat.encode(2, 1, 0), FASTER] and not lat.available[lat.encode(0, 1, 0), SLOWER]
    assert lat.terminal[lat.encode(0, 0, 9)] and lat.terminal.reshape(3, 3, 10)[..., -1].all()


def test_vehicle_ahead_collision_risk_and_terminal_nodes():
    # ego 25 m/s, lane 1; one vehicle 20 m ahead at 20 m/s. By hand (margin 5 m, TTC = gap / dv):
    # speed 20: same speed, skipped; speed 25: dv 5 -> 15/5 = 3 s (0.5), 20/5 = 4 s (1), 25/5 = 5 s (0.5);
    # speed 30: dv 10 -> 1.5 s (0.5 at 1, 2), 2 s (1 at 2), 2.5 s (0.5 at 2, 3) -> max per cell.
    env = scene([(20.0, 20.0)])
    lat = build_lattice(env)
    g = lat.grid
    assert not g[0].any() and not g[:, [0, 2]].any()
    np.testing.assert_array_equal(g[1, 1], [0, 0, 0, 0.5, 1, 0.5, 0, 0, 0, 0])
    np.testing.assert_array_equal(g[2, 1], [0, 0.5, 1, 0.5, 0, 0, 0, 0, 0, 0])
    term = lat.terminal.reshape(3, 3, 10)
    assert term[1, 1, 4] and term[2, 1, 2] and not term[1, 1, 3] and not term[0, 1, 4]
    assert term[..., :-1].sum() == 2
    feats = lat.features.reshape(3, 3, 10, -1)
    assert feats[1, 1, 4, F["collision"]] == 1 and feats[1, 1, 3, F["risk"]] == 0.5
    assert feats[1, 1, 0, F["risk_ahead"]] == 1 and feats[1, 1, 5, F["risk_ahead"]] == 0
    assert feats[1, 1, 0, F["time_to_risk"]] == pytest.approx(3 / 9)
    assert feats[1, 0, 0, F["time_to_risk"]] == 1 and feats[1, 0, 4, F["risk_right"]] == 1
    assert feats[1, 0, 4, F["risk_left"]] == 1  # off the road
    assert feats[1, 2, 4, F["risk_left"]] == 1 and feats[1, 2, 4, F["risk_right"]] == 1
    assert feats[0, 1, 5, F["risk_left"]] == 0
    env.close()


def test_features_finite_in_range_and_reward_formula(fast_env):
    lat = build_lattice(fast_env)
    assert lat.features.shape == (90, len(FEATURE_NAMES)) and lat.features.dtype == np.float32
    assert np.all(np.isfinite(lat.features)) and lat.features.min() >= 0 and lat.features.max() <= 1
    assert np.all(lat.features[:, F["bias"]] == 1)
    cfg = fast_env.unwrapped.config
    f = lat.features
    want = (
        cfg["collision_reward"] * f[:, F["risk"]]
        + cfg["right_lane_reward"] * f[:, F["lane"]]
        + cfg["high_speed_reward"] * f[:, F["speed"]]
    )
    np.testing.assert_allclose(lat.env_reward, want, atol=1e-6)
    assert lat.action_reward.tolist() == [cfg["lane_change_reward"], 0, cfg["lane_change_reward"], 0, 0]


def test_other_envs_build_valid_lattices():
    for env_id in ("merge-v0", "roundabout-v0"):
        env = make_env(HighwaySettings(env_id=env_id, config={}))
        env.reset(seed=0)
        lat = build_lattice(env)
        V, L, T = lat.shape
        assert lat.n_states == V * L * T and np.all(np.isfinite(lat.features))
        lattices_to_mdp([lat])  # valid TabularMDP
        a = expert_policy(HighwaySettings(env_id=env_id, config={}))(env)
        assert a in env.unwrapped.action_type.get_available_actions()
        env.close()


def test_batch_pads_to_common_size(fast_env):
    lat3 = build_lattice(fast_env)
    env4 = make_env(HighwaySettings(config={"lanes_count": 4}))
    env4.reset(seed=1)
    lat4 = build_lattice(env4)
    env4.close()
    mdp = lattices_to_mdp([lat3, lat4])
    assert mdp.batch_size == 2 and mdp.n_states == 120
    assert mdp.terminal[0, 90:].all() and not mdp.available[0, :, 90:].any()
    r = torch.from_numpy(np.stack([lat3.padded(120).env_reward, lat4.env_reward]))
    plan = value_iteration(mdp, r, horizon=10)
    assert torch.isfinite(plan.values).all()


# ---------------------------------------------------------------------- the expert
def brute_force_root_q(lat, reward_sa) -> np.ndarray:
    """max over all action sequences of the summed reward (deep_irl semantics), per root action."""
    q = np.full(5, -np.inf)
    T = lat.horizon
    for a0 in lat.root_actions():
        best = -np.inf
        for seq in itertools.product(range(5), repeat=T - 2):
            s, total, ok = lat.root, 0.0, True
            for a in (a0, *seq):
                if lat.terminal[s] and s != lat.root:
                    break
                if not lat.available[s, a]:
                    ok = False
                    break
                total += reward_sa(s, a)
                s = lat.next_state[s, a]
            if ok:
                total += lat.env_reward[s] if lat.terminal[s] else 0.0
                best = max(best, total)
        q[a0] = best
    return q


def test_expert_matches_brute_force_with_lane_change_reward():
    env = scene([(30.0, 20.0)], config={"lane_change_reward": -0.05})
    lat = build_lattice(env, horizon_s=5.0)  # T = 5 keeps the enumeration small
    dec = plan_root(lat, lat.state_action_reward())
    ref = brute_force_root_q(lat, lambda s, a: lat.env_reward[s] + lat.action_reward[a])
    np.testing.assert_allclose(dec.q, ref, atol=1e-9)
    assert dec.q[dec.action] == dec.q.max()
    env.close()


def test_expert_avoids_a_stopped_vehicle_ahead():
    env = scene([(50.0, 0.0)])
    pol = expert_policy()
    dec = pol.decide(env)
    assert dec.action in (LANE_LEFT, LANE_RIGHT)
    assert dec.lattice.available[dec.lattice.root, dec.action]
    assert dec.q[IDLE] < dec.q[dec.action] and dec.q[SLOWER] < dec.q[dec.action]
    idle_next = dec.lattice.next_state[dec.lattice.root, IDLE]
    assert dec.lattice.features[dec.lattice.next_state[idle_next, IDLE], F["collision"]] == 1
    for _ in range(4):
        _, _, terminated, _, info = env.step(pol(env))
        assert not info["crashed"]
    assert env.unwrapped.vehicle.lane_index[2] != 1
    env.close()


def test_expert_handles_a_terminal_root_and_picks_available_actions():
    env = scene([(10.0, 0.0)], lane=0)  # collision predicted within the first step
    lat = build_lattice(env)
    assert lat.terminal[lat.root]
    dec = plan_root(lat, lat.env_reward)
    assert dec.lattice.available[lat.root, dec.action] and np.isfinite(dec.q[dec.action])
    assert dec.q[LANE_LEFT] == -np.inf  # left-most lane: no lane change off the road
    env.close()


def test_reward_fn_planner_equals_expert_for_the_env_reward(fast_env):
    cfg = fast_env.unwrapped.config

    def reward_fn(f: np.ndarray) -> np.ndarray:
        return (
            cfg["collision_reward"] * f[:, F["risk"]]
            + cfg["right_lane_reward"] * f[:, F["lane"]]
            + cfg["high_speed_reward"] * f[:, F["speed"]]
        )

    a, b = TTCPlanner(reward_fn).decide(fast_env), expert_policy().decide(fast_env)
    assert a.action == b.action
    np.testing.assert_allclose(a.q, b.q, atol=1e-5)
    with pytest.raises(ValueError, match="finite node rewards"):
        TTCPlanner(lambda f: np.zeros(3))(fast_env)


def _speed_minus_risk(f: np.ndarray) -> np.ndarray:
    return f[:, F["speed"]] - 2.0 * f[:, F["risk"]] + 0.3 * f[:, F["lane"]]


def test_sampling_planner_draws_from_the_maxent_root_policy(fast_env):
    """choice="sample": the root policy of soft value iteration (0 where unavailable, its mode the
    greedy action as the reward is scaled up), drawn with the seed reset per episode."""
    from deep_irl.envs.policies import root_policy

    lat = build_lattice(fast_env)
    r = _speed_minus_risk(lat.features).astype(np.float64)
    p = root_policy(lat, r)
    assert p.shape == (5,) and p.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(p[~lat.available[lat.root]] == 0) and np.all(p[lat.available[lat.root]] > 0)
    cold = root_policy(lat, 1e3 * r)
    assert int(np.argmax(cold)) == plan_root(lat, 1e3 * r).action and cold.max() > 0.99
    planner = TTCPlanner(_speed_minus_risk, choice="sample")
    planner.reset(3)
    draws = [planner.decide(fast_env).action for _ in range(400)]  # the same scene: the same p
    np.testing.assert_allclose(np.bincount(draws, minlength=5) / 400, p, atol=0.08)
    planner.reset(3)
    assert [planner.decide(fast_env).action for _ in range(20)] == draws[:20]
    with pytest.raises(ValueError, match="choice must be one of greedy, sample"):
        TTCPlanner(_speed_minus_risk, choice="argmax")


def test_a_colder_draw_is_the_root_policy_sharpened(fast_env):
    """temperature t: the draw is from p^(1/t) renormalised (0 stays 0), the soft Q-values'
    softmax at t; 1 is the policy itself, and a cold draw keeps the policy's mode."""
    from deep_irl.envs.policies import root_policy, sharpened

    lat = build_lattice(fast_env)
    p = root_policy(lat, _speed_minus_risk(lat.features).astype(np.float64))
    q = sharpened(p, 0.5)
    ref = np.where(p > 0, p**2, 0.0) / np.sum(p**2)
    np.testing.assert_allclose(q, ref, rtol=1e-12, atol=0)
    assert np.array_equal(q > 0, p > 0) and sharpened(p, 1.0) is p
    assert int(np.argmax(sharpened(p, 0.01))) == int(np.argmax(p)) and sharpened(p, 0.01).max() > 0.99
    planner = TTCPlanner(_speed_minus_risk, choice="sample", temperature=0.5)
    planner.reset(3)
    draws = [planner.decide(fast_env).action for _ in range(400)]
    np.testing.assert_allclose(np.bincount(draws, minlength=5) / 400, q, atol=0.08)
    np.testing.assert_allclose(np.exp(planner.last.q), q, rtol=1e-12)
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
            TTCPlanner(_speed_minus_risk, choice="sample", temperature=bad)


def test_collision_cost_is_subtracted_on_predicted_collision_nodes(fast_env):
    lat = build_lattice(fast_env)
    base = TTCPlanner(_speed_minus_risk).reward(lat)
    costly = TTCPlanner(_speed_minus_risk, collision_cost=10.0).reward(lat)
    np.testing.assert_allclose(costly, base - 10.0 * lat.features[:, F["collision"]], rtol=0, atol=1e-12)
    # the expert plans with the env's own reward, untouched
    np.testing.assert_array_equal(
        TTCPlanner(None, collision_cost=10.0).reward(lat), TTCPlanner(None).reward(lat)
    )
    with pytest.raises(ValueError, match="collision_cost must be a finite cost >= 0"):
        TTCPlanner(_speed_minus_risk, collision_cost=-1.0)


# ---------------------------------------------------------------------- collection and evaluation
def test_collected_decisions_round_trip(tmp_path):
    import collect_highway

    settings = EXPERT_SETTINGS.replace(max_steps=3)
    ds, summary = collect_highway.collect(settings, episodes=2, seed=5, keep_crashed=True)
    assert len(ds) == ds.n_maps == summary["decisions"] == 6
    path = tmp_path / "hw.npz"
    ds.save(path)
    back = TTCLatticeDataset.load(path)
    for key in ("node_features", "next_state", "available", "terminal", "true_reward"):
        np.testing.assert_array_equal(getattr(back, key), getattr(ds, key))
    assert back.feature_names == list(FEATURE_NAMES) and back.action_names == list(ACTION_NAMES)
    assert set(back.extras) >= {"episode", "step", "speed", "lane", "crashed", "reward", "root"}
    for j in range(len(back)):
        nodes, acts = back.trajectories[j], back.actions[j]
        root = int(back.extras["root"][j])
        assert nodes[0] == root and len(acts) == 1 and back.available[j, root, acts[0]]
        if len(nodes) == 2:
            assert nodes[1] == back.next_state[j, root, acts[0]]
    assert back.mdp().n_states == 90 and back.trajectory_tensor() is not None
    assert back.meta["env_config"] == dict(EXPERT_SETTINGS.config)
    again, _ = collect_highway.collect(settings, episodes=2, seed=5, keep_crashed=True)
    np.testing.assert_array_equal(again.node_features, ds.node_features)  # reproducible from the seed


def test_evaluate_returns_all_metrics():
    keys = {
        "crash_rate",
        "crashes",
        "mean_return",
        "mean_speed",
        "right_lane_share",
        "episode_lengths",
        "action_histogram",
    }
    for policy in (expert_policy(), idle_policy, RandomPolicy(0)):
        out = drive_policy(policy, episodes=2, seed=0, max_steps=3)
        assert keys <= set(out)
        assert all(1 <= n <= 3 for n in out["episode_lengths"])
        assert sum(out["action_histogram"].values()) == sum(out["episode_lengths"])
        assert 0 <= out["crash_rate"] <= 1 and 0 <= out["right_lane_share"] <= 1
        assert np.isfinite(out["mean_return"]) and out["mean_speed"] > 0
    assert drive_policy(idle_policy, 1, max_steps=2)["action_histogram"]["IDLE"] == 2


def test_merge_drives_equals_one_drive():
    """Chunks of consecutive seeds merge to what one evaluation of all their episodes returns."""
    whole = drive_policy(RandomPolicy(0), episodes=3, seed=7, max_steps=4)
    parts = [
        drive_policy(RandomPolicy(0), episodes=2, seed=7, max_steps=4),
        drive_policy(RandomPolicy(0), 1, seed=9, max_steps=4),
    ]
    merged = merge_drives(parts)
    assert set(merged) == set(whole)
    for key, value in whole.items():
        if key == "wall_s":
            continue
        if isinstance(value, float):
            assert merged[key] == pytest.approx(value, rel=1e-12, nan_ok=True), key
        elif isinstance(value, list) and value and isinstance(value[0], float):
            np.testing.assert_allclose(merged[key], value, rtol=1e-12, err_msg=key)
        elif isinstance(value, dict) and key == "action_share":
            assert merged[key] == pytest.approx(value), key
        else:
            assert merged[key] == value, key
    with pytest.raises(ValueError, match="not consecutive"):
        merge_drives([parts[1], parts[0]])


def test_record_episode_frames():
    frames = record_episode(idle_policy, seed=0, max_steps=2)
    assert frames.dtype == np.uint8 and frames.ndim == 4 and frames.shape[0] == 3 and frames.shape[-1] == 3
    assert frames.max() > 0
