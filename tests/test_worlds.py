"""Benchmark worlds and their experts: definitions on hand-built maps, expert optimality, datasets."""

from __future__ import annotations

import itertools
import os

import numpy as np
import pytest
import torch

from deep_irl.data import GridDataset
from deep_irl.data.experts import ExpertWorld, greedy_policy, rollout, sample_starts, world_mdp
from deep_irl.data.worlds import (
    NavigationCost,
    binaryworld_feature_names,
    binaryworld_features,
    binaryworld_reward,
    generate_terrain,
    make_binaryworld,
    make_navigation,
    make_objectworld,
    navigation_cost,
    navigation_features,
    navigation_reward,
    objectworld_feature_names,
    objectworld_features,
    objectworld_reward,
)
from deep_irl.data.worlds.navigation import BUILDING, GRASS, PATH, ROAD, WATER, path_actions
from deep_irl.mdp import MOVES_8, GridMDP
from deep_irl.planning import least_cost_path, path_cost, value_iteration

DATA = os.path.join(os.path.dirname(__file__), "..", "data")


# ---------------------------------------------------------------------- ObjectWorld
def test_objectworld_features_hand_built():
    objects = np.array([[1, 1, 0, 1], [5, 5, 1, 0]])
    f = objectworld_features(objects, (7, 7))
    assert objectworld_feature_names() == ["dist_inner_0", "dist_inner_1", "dist_outer_0", "dist_outer_1"]
    rr, cc = np.mgrid[0:7, 0:7]
    d_a, d_b = np.hypot(rr - 1, cc - 1), np.hypot(rr - 5, cc - 5)
    np.testing.assert_allclose(f[0], d_a, atol=1e-6)  # inner 0: object A
    np.testing.assert_allclose(f[1], d_b, atol=1e-6)  # inner 1: object B
    np.testing.assert_allclose(f[2], d_b, atol=1e-6)  # outer 0: object B
    np.testing.assert_allclose(f[3], d_a, atol=1e-6)  # outer 1: object A
    assert f.dtype == np.float32


def test_objectworld_absent_colour_gets_the_diagonal_cap():
    f = objectworld_features(np.array([[2, 3, 0, 0]]), (6, 9))
    cap = np.hypot(5, 8)
    np.testing.assert_allclose(f[1], cap, rtol=1e-6)
    np.testing.assert_allclose(f[3], cap, rtol=1e-6)
    assert np.all(np.isfinite(f)) and f[0, 2, 3] == 0.0
    empty = objectworld_features(np.zeros((0, 4), dtype=int), (4, 4))
    np.testing.assert_allclose(empty, np.hypot(3, 3), rtol=1e-6)
    assert np.all(objectworld_reward(empty) == 0)


def test_objectworld_reward_hand_checked():
    # A: inner 0 / outer 0 at (3, 3); B: inner 1 / outer 1 at (3, 6).
    r = objectworld_reward(objectworld_features(np.array([[3, 3, 0, 0], [3, 6, 1, 1]]), (10, 10)))
    expect = {
        (3, 5): 1,  # d_inner0 = 2, d_outer1 = 1
        (3, 4): 1,  # d_inner0 = 1, d_outer1 = 2 (boundary counts as within)
        (4, 5): 1,  # sqrt 5 <= 3, sqrt 2 <= 2
        (3, 3): -1,  # d_outer1 = 3
        (3, 0): -1,  # d_inner0 = 3 exactly: within
        (1, 5): -1,  # d_inner0 = 2.83, d_outer1 = 2.24
        (0, 0): 0,  # d_inner0 = 4.24
        (3, 8): 0,  # near outer 1 but d_inner0 = 5
        (5, 6): 0,  # d_inner0 = 3.61
    }
    for cell, v in expect.items():
        assert r[cell] == v, cell


def test_objectworld_reward_matches_brute_force():
    rng = np.random.default_rng(3)
    objs = np.column_stack([rng.integers(0, 12, (10, 2)), rng.integers(0, 2, (10, 2))])
    r = objectworld_reward(objectworld_features(objs, (12, 12)))

    def near(row, col, part, colour, radius):
        sel = objs[objs[:, 2 + part] == colour]
        return len(sel) > 0 and np.hypot(sel[:, 0] - row, sel[:, 1] - col).min() <= radius

    for row, col in itertools.product(range(12), range(12)):
        want = (1 if near(row, col, 1, 1, 2) else -1) if near(row, col, 0, 0, 3) else 0
        assert r[row, col] == want


# ---------------------------------------------------------------------- BinaryWorld
def test_binaryworld_features_and_names():
    blue = np.zeros((5, 5), dtype=bool)
    blue[1, 2] = True  # the up-neighbour of (2, 2)
    f = binaryworld_features(blue)
    names = binaryworld_feature_names()
    assert f.shape == (9, 5, 5) and len(set(names)) == 9
    assert f[:, 2, 2].tolist() == [float(n == "blue_-1_0") for n in names]
    assert names[4] == "blue_0_0" and np.array_equal(f[4], blue)
    # off-map neighbours count as not blue
    full = binaryworld_features(np.ones((3, 3), dtype=bool))
    assert full[:, 0, 0].sum() == 4 and full[:, 1, 1].sum() == 9 and full[:, 0, 1].sum() == 6


def test_binaryworld_reward_four_and_five_blue():
    blue = np.zeros((7, 7), dtype=bool)
    blue[0:3, 0:3] = [[1, 0, 1], [0, 1, 0], [1, 0, 0]]  # 4 blue around (1, 1)
    blue[4:7, 4:7] = [[1, 1, 0], [1, 0, 1], [0, 1, 0]]  # 5 blue around (5, 5)
    r = binaryworld_reward(binaryworld_features(blue))
    assert r[1, 1] == 1.0 and r[5, 5] == -1.0
    padded = np.pad(blue, 1)
    for row, col in itertools.product(range(7), range(7)):
        n = padded[row : row + 3, col : col + 3].sum()
        assert r[row, col] == {4: 1.0, 5: -1.0}.get(int(n), 0.0)


# ---------------------------------------------------------------------- experts
def _objectworld_batch(n: int, size: int, seed: int) -> np.ndarray:
    ds = make_objectworld(ExpertWorld(n_maps=n, size=size, demos_per_map=1, demo_length=1, seed=seed))
    return np.stack(ds.true_reward)


def test_rollout_follows_greedy_without_slip():
    reward = _objectworld_batch(3, 12, seed=1)
    mdp = world_mdp(3, 12, slip=0.0)
    greedy = greedy_policy(mdp, reward, 0.9).reshape(3, -1).numpy()
    rng = np.random.default_rng(0)
    batch = np.repeat(np.arange(3), 50)
    starts = np.concatenate([sample_starts(np.ones((12, 12), bool), 50, rng) for _ in range(3)])
    states, actions, lengths = rollout(mdp, torch.as_tensor(greedy).view(3, 12, 12), batch, starts, 10, rng)
    assert np.all(lengths == 10) and np.array_equal(states[:, 0], starts)
    np.testing.assert_array_equal(actions, greedy[batch[:, None], states])
    r, c = states // 12, states % 12
    dr = np.array([m[0] for m in mdp.moves])[actions[:, :-1]]
    dc = np.array([m[1] for m in mdp.moves])[actions[:, :-1]]
    tr, tc = r[:, :-1] + dr, c[:, :-1] + dc
    off = (tr < 0) | (tr >= 12) | (tc < 0) | (tc >= 12)  # invalid="stay": bumping a wall stays put
    np.testing.assert_array_equal(r[:, 1:], np.where(off, r[:, :-1], tr))
    np.testing.assert_array_equal(c[:, 1:], np.where(off, c[:, :-1], tc))


def test_greedy_expert_is_optimal_on_a_corridor():
    mdp = world_mdp(1, 3, slip=0.0)
    reward = np.zeros((1, 3, 3))
    reward[0, 0, 2] = 1.0
    greedy = greedy_policy(mdp, reward, 0.9)[0]
    assert greedy[0, 2] == 0  # stay on the reward
    assert mdp.moves[int(greedy[0, 0])] == (0, 1) and mdp.moves[int(greedy[2, 2])] == (-1, 0)


def test_rollout_slip_rate_and_chosen_actions():
    mdp = world_mdp(1, 9, slip=0.3)
    greedy = torch.full((1, 9, 9), 2)  # always choose "right"
    rng = np.random.default_rng(5)
    K = 20000
    states, actions, _ = rollout(mdp, greedy, np.zeros(K, int), np.full(K, 4 * 9 + 4), 2, rng)
    assert np.all(actions == 2)  # the chosen action is recorded, not the executed one
    moved = states[:, 1] - states[:, 0]
    # executed = chosen with prob 0.7 + 0.3 / 5; each of the other 4 actions with prob 0.06
    freq = {d: np.mean(moved == d) for d in (0, 1, -1, 9, -9)}
    assert abs(freq[1] - 0.76) < 0.015
    for d in (0, -1, 9, -9):
        assert abs(freq[d] - 0.06) < 0.01


def test_rollout_stops_at_terminal():
    passable = torch.ones(1, 1, 4, dtype=torch.bool)
    goals = torch.zeros_like(passable)
    goals[0, 0, 3] = True
    mdp = GridMDP(passable, connectivity=4, invalid="mask", goals=goals)
    reward = torch.tensor([[[-1.0, -1.0, -1.0, 0.0]]], dtype=torch.float64)
    greedy = value_iteration(mdp, reward, gamma=0.9).greedy
    states, actions, lengths = rollout(
        mdp, greedy, np.zeros(1, int), np.zeros(1, int), 7, np.random.default_rng()
    )
    assert lengths[0] == 4 and states[0, :4].tolist() == [0, 1, 2, 3]
    assert actions[0, :3].tolist() == [2, 2, 2] and np.all(actions[0, 3:] == -1)


def test_world_datasets_demonstrations():
    for make in (make_objectworld, make_binaryworld):
        ds = make(ExpertWorld(n_maps=3, size=10, demos_per_map=7, demo_length=8, seed=2))
        assert ds.n_maps == 3 and len(ds) == 21 and np.array_equal(ds.traj_map, np.repeat(np.arange(3), 7))
        assert all(len(t) == 8 and len(a) == 8 for t, a in zip(ds.trajectories, ds.actions, strict=True))
        assert (ds.connectivity, ds.invalid, ds.slip) == (4, "stay", 0.3)
        assert ds.meta["generator"] == make.__name__[len("make_") :] and ds.meta["gamma"] == 0.9
        assert ds.meta["seed"] == 2
        # the recorded actions are the greedy ones of the true reward
        greedy = greedy_policy(ds.mdp(), np.stack(ds.true_reward), 0.9).numpy()
        for t, a, m in zip(ds.trajectories, ds.actions, ds.traj_map, strict=True):
            np.testing.assert_array_equal(a, greedy[m, t[:, 0], t[:, 1]])


# ---------------------------------------------------------------------- navigation
def test_navigation_features_and_cost_hand_checked():
    terrain = np.full((3, 5), GRASS)
    terrain[1, 0] = BUILDING
    terrain[1, 4] = WATER
    terrain[0, 2] = ROAD
    terrain[2, 2] = PATH
    f = navigation_features(terrain, cell_size=0.5, clip_m=10.0)
    assert f.shape == (6, 3, 5) and f.dtype == np.float32
    assert (
        f[:4, 1, 0].sum() == 0 and f[0, 0, 2] == 1 and f[1, 2, 2] == 1 and f[3, 1, 4] == 1 and f[2, 1, 2] == 1
    )
    assert (
        f[4, 1, 2] == pytest.approx(1.0) and f[4, 0, 1] == pytest.approx(0.5 * np.sqrt(2)) and f[4, 1, 0] == 0
    )
    assert f[5, 0, 2] == pytest.approx(0.5 * np.sqrt(5)) and f[5, 1, 4] == 0
    clipped = navigation_features(terrain, cell_size=0.5, clip_m=1.0)
    assert clipped[4].max() == pytest.approx(1.0) and clipped[5, 1, 0] == pytest.approx(1.0)
    no_b = navigation_features(np.full((2, 2), GRASS), clip_m=7.0)
    assert np.all(no_b[4:] == 7.0)
    p = NavigationCost()
    cost = navigation_cost(f, p)
    want = p.road + p.building_weight * np.exp(-np.hypot(1, 2) * 0.5 / p.building_sigma)
    want += p.water_weight * np.exp(-0.5 * np.sqrt(5) / p.water_sigma)
    assert cost[0, 2] == pytest.approx(want, rel=1e-5)
    assert cost[1, 4] > p.water  # water is very costly
    reward = navigation_reward(f, terrain != BUILDING, p)
    assert reward[1, 0] == 0 and reward[0, 2] == pytest.approx(-want, rel=1e-5)


def test_generated_terrain_properties():
    from scipy.ndimage import label

    for seed in range(5):
        terrain = generate_terrain(32, np.random.default_rng(seed))
        passable = terrain != BUILDING
        assert set(np.unique(terrain)) <= {ROAD, PATH, GRASS, WATER, BUILDING}
        assert np.any(terrain == ROAD) and np.any(terrain == BUILDING)
        assert label(passable)[1] == 1  # one connected region
        cost = navigation_cost(navigation_features(terrain))
        assert np.all(cost[passable] > 0) and np.all(np.isfinite(cost))


def _brute_force_least_cost(passable: np.ndarray, cost: np.ndarray, start, goal) -> float:
    """Minimum over all simple 8-connected paths (no corner cutting) by depth-first search."""
    H, W = passable.shape
    best = [np.inf]

    def moves(r, c):
        for dr, dc in MOVES_8[1:]:
            nr, nc = r + dr, c + dc
            if 0 <= nr < H and 0 <= nc < W and passable[nr, nc]:
                if dr and dc and not (passable[r + dr, c] and passable[r, c + dc]):
                    continue
                yield nr, nc

    def dfs(cell, seen, total):
        if total >= best[0]:
            return
        if cell == goal:
            best[0] = total
            return
        for nxt in moves(*cell):
            if nxt not in seen:
                dfs(nxt, seen | {nxt}, total + cost[nxt])

    dfs(tuple(start), {tuple(start)}, cost[tuple(start)])
    return best[0]


def test_least_cost_path_matches_brute_force_on_tiny_maps():
    rng = np.random.default_rng(0)
    for _ in range(5):
        passable = rng.random((4, 4)) > 0.2
        passable[0, 0] = passable[3, 3] = True
        cost = rng.uniform(0.5, 3.0, (4, 4))
        want = _brute_force_least_cost(passable, cost, (0, 0), (3, 3))
        path = least_cost_path(passable, cost, (0, 0), (3, 3), connectivity=8)
        if not np.isfinite(want):
            assert path is None
            continue
        assert path_cost(cost, path) == pytest.approx(want)


def test_navigation_experts_are_optimal():
    ds = make_navigation(n_terrains=2, size=16, goals_per_terrain=2, paths_per_goal=(2, 3), seed=4)
    assert ds.n_maps == 4 and (ds.connectivity, ds.invalid, ds.slip) == (8, "mask", 0.0)
    assert ds.map_group.tolist() == [0, 0, 1, 1]
    a, b = ds.split((0.5, 0.5))
    assert set(a.map_group.tolist()).isdisjoint(b.map_group.tolist())  # a terrain stays on one side
    # finite-horizon hard value iteration with the goal terminal, gamma 1: V_0(s) = -least cost
    mdp = ds.mdp()
    reward = ds.true_reward_tensor().double()
    values = value_iteration(mdp, reward, horizon=16 * 16, gamma=1.0).values[0]
    for j, (path, acts) in enumerate(zip(ds.trajectories, ds.actions, strict=True)):
        m = int(ds.traj_map[j])
        goal = np.argwhere(ds.goals[m])
        assert len(goal) == 1 and np.array_equal(path[-1], goal[0])
        assert np.hypot(*(path[0] - path[-1])) * 0.5 >= 6.0
        cost = -ds.true_reward[m].astype(np.float64)
        assert path_cost(cost, path) == pytest.approx(-float(values[m, path[0][0], path[0][1]]), rel=1e-5)
        assert np.array_equal(np.array(MOVES_8)[acts], np.diff(path, axis=0))
        assert np.array_equal(acts, path_actions(path))
    starts = [tuple(t[0]) for t, m in zip(ds.trajectories, ds.traj_map, strict=True) if m == 0]
    assert len(set(starts)) == len(starts)  # distinct starts per goal
    g = [tuple(np.argwhere(ds.goals[m])[0]) for m in (0, 1)]
    assert g[0] != g[1] and np.array_equal(ds.features[0], ds.features[1])


# ---------------------------------------------------------------------- datasets on disk
@pytest.mark.parametrize(
    "make, kwargs",
    [
        (lambda seed: make_objectworld(ExpertWorld(2, 8, 4, 5, seed)), {}),
        (lambda seed: make_binaryworld(ExpertWorld(2, 8, 4, 5, seed)), {}),
        (make_navigation, dict(n_terrains=2, size=16, goals_per_terrain=2)),
    ],
)
def test_round_trip_and_seed(make, kwargs, tmp_path):
    ds = make(seed=7, **kwargs)
    ds.validate()
    path = tmp_path / "ds.npz"
    ds.save(path)
    back = GridDataset.load(path)
    _assert_same(ds, back)
    assert back.meta == ds.meta
    _assert_same(ds, make(seed=7, **kwargs))
    other = make(seed=8, **kwargs)
    assert not all(np.array_equal(a, b) for a, b in zip(ds.features, other.features, strict=True))


def _assert_same(a: GridDataset, b: GridDataset) -> None:
    assert a.feature_names == b.feature_names and a.feature_units == b.feature_units
    assert (a.connectivity, a.invalid, a.slip) == (b.connectivity, b.invalid, b.slip)
    np.testing.assert_array_equal(a.traj_map, b.traj_map)
    np.testing.assert_array_equal(a.cell_size, b.cell_size)
    for key in ("features", "passable", "true_reward", "trajectories", "actions", "goals"):
        xs, ys = getattr(a, key), getattr(b, key)
        assert (xs is None) == (ys is None), key
        for x, y in zip(xs or [], ys or [], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=key)


@pytest.mark.parametrize("name", ["objectworld", "binaryworld", "navigation"])
def test_shipped_datasets(name):
    path = os.path.join(DATA, f"{name}.npz")
    ds = GridDataset.load(path)
    assert os.path.getsize(path) < 3e6
    assert ds.meta["generator"] == name and ds.meta["seed"] == 0
    assert all(p.shape == (32, 32) for p in ds.passable) and ds.true_reward is not None
    if name == "navigation":
        assert ds.n_maps == 100 and ds.goals is not None and np.all(ds.cell_size == 0.5)
        fresh = make_navigation()
    else:
        assert ds.n_maps == 16 and len(ds) == 16 * 128 and all(len(t) == 8 for t in ds.trajectories)
        fresh = (make_objectworld if name == "objectworld" else make_binaryworld)()
    # the shipped file is what the code generates (else: deep-irl-worlds out=data)
    _assert_same(ds, fresh)
