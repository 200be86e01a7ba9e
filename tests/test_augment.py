"""Augmentation by the grid's symmetries: a transformed demonstration is a valid demonstration of
the transformed map, and the planner's expected visitation of the transformed map is the
transformed expected visitation (float64, on non-square maps with walls, goals and slip)."""

import numpy as np
import pytest
import torch

from deep_irl.data import GridDataset, Problem, load_dataset
from deep_irl.data.augment import GROUPS, Symmetry, action_permutation, augment, transform
from deep_irl.data.experts import ExpertWorld
from deep_irl.mdp import MOVES_4, MOVES_8
from deep_irl.planning import PlannerSpec, demo_log_likelihood, expected_visitation, soft_value_iteration

D4 = GROUPS["d4"]


def small_dataset(connectivity=8, slip=0.0, goals=False, seed=0):
    """Two non-square maps with walls and a few valid random walks (with actions)."""
    rng = np.random.default_rng(seed)
    moves = MOVES_8 if connectivity == 8 else MOVES_4
    feats, passable, trajs, tmap, acts, goal_maps = [], [], [], [], [], []
    for m, (H, W) in enumerate([(5, 7), (6, 4)]):
        p = rng.random((H, W)) > 0.15
        p[0, 0] = True
        g = np.zeros((H, W), bool)
        feats.append(rng.normal(size=(3, H, W)).astype(np.float32))
        passable.append(p)
        goal_maps.append(g)
        for _ in range(1 if goals else 3):
            cells, actions = [(0, 0)], []
            for _ in range(6):
                r, c = cells[-1]
                ok = []
                for a, (dr, dc) in enumerate(moves):
                    rr, cc = r + dr, c + dc
                    if not (0 <= rr < H and 0 <= cc < W and p[rr, cc]):
                        continue
                    if dr and dc and not (p[r + dr, c] and p[r, c + dc]):
                        continue
                    ok.append(a)
                a = int(rng.choice(ok))
                actions.append(a)
                cells.append((r + moves[a][0], c + moves[a][1]))
            if goals:  # the walk ends at its map's goal, reached once
                first = cells.index(cells[-1])
                cells, actions = cells[: first + 1], actions[:first]
                g[cells[-1]] = True
            trajs.append(np.array(cells))
            acts.append(np.array(actions, dtype=np.int64))
            tmap.append(m)
    return GridDataset(
        features=feats,
        passable=passable,
        feature_names=["a", "b", "c"],
        trajectories=trajs,
        traj_map=np.array(tmap),
        actions=acts,
        goals=goal_maps if goals else None,
        true_reward=[-np.abs(f[0]) for f in feats],
        connectivity=connectivity,
        slip=slip,
    )


def test_symmetries_form_the_dihedral_group():
    a = np.arange(12).reshape(3, 4)
    images = {
        Symmetry(r, f).array(a).tobytes() + bytes(Symmetry(r, f).array(a).shape)
        for r in range(4)
        for f in (0, 1)
    }
    assert len(images) == 8  # eight distinct transforms of an asymmetric array
    for s in D4:
        # cells follow their values
        rc = np.argwhere(np.ones_like(a, bool))
        out = s.cells(rc, a.shape)
        assert np.array_equal(s.array(a)[out[:, 0], out[:, 1]], a[rc[:, 0], rc[:, 1]]), s
        assert s.array(a).shape == s.shape(a.shape)
        for moves in (MOVES_4, MOVES_8):  # moves follow the cells they connect
            perm = action_permutation(s, moves)
            assert sorted(perm.tolist()) == list(range(len(moves)))
            for i, m in enumerate(moves):
                src = np.array([[1, 1]])
                dst = src + np.array([m])
                big = (4, 4)
                assert tuple((s.cells(dst, big) - s.cells(src, big))[0]) == moves[perm[i]]


@pytest.mark.parametrize("connectivity,slip,goals", [(8, 0.0, False), (4, 0.3, False), (8, 0.0, True)])
def test_transformed_demonstrations_are_valid_and_planning_commutes(connectivity, slip, goals):
    ds = small_dataset(connectivity, slip, goals)
    base = Problem(ds, PlannerSpec(horizon="demos", reach_goal=goals))
    b0 = base.batch()
    r0 = (
        -torch.from_numpy(
            np.stack([np.pad(f[0], ((0, 6 - f.shape[1]), (0, 7 - f.shape[2]))) for f in ds.features])
        )
        .double()
        .abs()
    )
    for s in D4:
        t = transform(ds, s)  # GridDataset validates every cell, move and action on construction
        for j in range(len(ds)):
            assert len(t.trajectories[j]) == len(ds.trajectories[j])
        prob = Problem(t, PlannerSpec(horizon="demos", reach_goal=goals))
        b = prob.batch()
        # the same reward, transformed with its map
        r = torch.zeros_like(b.mdp.state_mask, dtype=torch.float64)
        for i, f in enumerate(t.features):
            H, W = f.shape[1:]
            r[i, :H, :W] = -torch.from_numpy(np.abs(f[0].astype(np.float64)))
        kw = {"horizon": b.horizon, "gamma": 1.0, **({"reach_goal": True} if goals else {})}
        kw0 = {"horizon": b0.horizon, "gamma": 1.0, **({"reach_goal": True} if goals else {})}
        D = expected_visitation(soft_value_iteration(b.mdp, r, method="log", **kw), b.starts)
        D0 = expected_visitation(soft_value_iteration(b0.mdp, r0, method="log", **kw0), b0.starts)
        for i, f in enumerate(ds.features):
            H, W = f.shape[1:]
            Hs, Ws = s.shape((H, W))
            want = s.array(D0[i, :H, :W].numpy())
            assert np.allclose(D[i, :Hs, :Ws].numpy(), want, atol=1e-10), (s, i)
            assert np.allclose(b.expert[i, :Hs, :Ws].numpy(), s.array(b0.expert[i, :H, :W].numpy()))
        # and each demonstration is exactly as likely as the original
        ll = demo_log_likelihood(b.mdp, r, b.demos, **kw)
        ll0 = demo_log_likelihood(b0.mdp, r0, b0.demos, **kw0)
        assert torch.allclose(ll, ll0, atol=1e-10), s


def test_augment_keeps_map_groups_and_counts():
    ds = load_dataset(
        __import__("deep_irl.app.common", fromlist=["x"]).resolve_path("pkg://datasets/objectworld.npz")
    )
    sub = ds.subset(range(3))
    aug = augment(sub, "d4")
    assert aug.n_maps == 24 and len(aug) == 8 * len(sub)
    assert np.array_equal(np.bincount(aug.map_group), np.full(3, 8))
    assert augment(sub, "none") is sub
    with pytest.raises(ValueError, match="augmentation must be one of"):
        augment(sub, "rot45")


def test_neighbour_channels_follow_the_transform():
    """BinaryWorld's features name neighbours (blue_<dr>_<dc>): transforming the colour grid and
    recomputing the features equals transforming the feature maps with their channels permuted."""
    from deep_irl.data.augment import channel_offsets
    from deep_irl.data.worlds.binaryworld import binaryworld_features, make_binaryworld

    ds = make_binaryworld(ExpertWorld(n_maps=2, size=9, demos_per_map=3, seed=3))
    assert channel_offsets(ds)[0] == (-1, -1) and channel_offsets(ds)[4] == (0, 0)
    blue = ds.features[0][4] > 0.5  # the centre channel is the cell's own colour
    for s in D4:
        t = transform(ds, s)
        assert np.array_equal(t.features[0], binaryworld_features(s.array(blue))), s
