"""The dataset format: round trips, split by map, conversion to planner tensors, and every
validation error (each names the file, the item and the fix)."""

import numpy as np
import pytest

from deep_irl.data import FORMAT_VERSION, DatasetError, GridDataset, TTCLatticeDataset, load_dataset


def small_grid(**kw) -> GridDataset:
    rng = np.random.default_rng(0)
    p0 = np.ones((4, 5), dtype=bool)
    p0[1, 2] = False
    args = dict(
        features=[rng.random((2, 4, 5)).astype(np.float32), rng.random((2, 3, 3)).astype(np.float32)],
        passable=[p0, np.ones((3, 3), dtype=bool)],
        feature_names=["a", "b"],
        trajectories=[np.array([[0, 0], [1, 1], [2, 1]]), np.array([[0, 0], [0, 1]]), np.array([[2, 2]])],
        traj_map=[0, 1, 1],
        goals=[np.zeros((4, 5), bool), np.zeros((3, 3), bool)],
        true_reward=[rng.random((4, 5)), rng.random((3, 3))],
        cell_size=[0.5, 1.0],
        origin=[[1.0, 2.0], [0.0, 0.0]],
        feature_units=["m", "1"],
        meta={"generator": "test", "seed": 0},
    )
    args.update(kw)
    return GridDataset(**args)


def small_lattice(**kw) -> TTCLatticeDataset:
    nxt = np.array([[[1, 2], [1, 1], [2, 2]]] * 2)
    args = dict(
        node_features=np.random.default_rng(0).random((2, 3, 4)).astype(np.float32),
        next_state=nxt,
        available=np.ones((2, 3, 2), dtype=bool),
        terminal=np.array([[False, False, True]] * 2),
        feature_names=["f0", "f1", "f2", "f3"],
        trajectories=[np.array([0, 2]), np.array([0])],
        traj_map=[0, 1],
        actions=[np.array([1]), np.array([0])],
        true_reward=np.zeros((2, 3)),
        action_names=["x", "y"],
        extras={"episode": np.array([0, 0])},
    )
    args.update(kw)
    return TTCLatticeDataset(**args)


def test_grid_round_trip(tmp_path):
    ds = small_grid()
    path = tmp_path / "d.npz"
    ds.save(path)
    back = load_dataset(path)
    assert isinstance(back, GridDataset) and back.source == str(path)
    assert back.feature_names == ds.feature_names and back.feature_units == ["m", "1"]
    for a, b in zip(ds.features, back.features, strict=True):
        assert a.shape == b.shape and np.allclose(a, b)
    assert all(np.array_equal(a, b) for a, b in zip(ds.passable, back.passable, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(ds.trajectories, back.trajectories, strict=True))
    assert np.allclose(back.cell_size, [0.5, 1.0]) and np.allclose(back.origin, [[1, 2], [0, 0]])
    assert back.meta == {"generator": "test", "seed": 0}
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves nothing behind


def test_split_by_map_and_planner_tensors():
    ds = small_grid()
    a, b = ds.split((0.5, 0.5), seed=1)
    assert a.n_maps + b.n_maps == 2 and len(a) + len(b) == 3
    assert set(a.traj_map.tolist()) <= {0} and set(b.traj_map.tolist()) <= {0}
    mdp = ds.mdp()
    assert mdp.batch_size == 2 and mdp.state_shape == (4, 5)
    assert not mdp.state_mask[1, 3:].any() and not mdp.state_mask[1, :, 3:].any()  # padding
    feats = ds.feature_tensor()
    assert feats.shape == (2, 2, 4, 5) and float(feats[1, :, 3:].abs().sum()) == 0.0
    trajs = ds.trajectory_tensor([1])
    assert trajs.batch.tolist() == [0, 0] and trajs.states[0, :2].tolist() == [0, 1]
    full = ds.trajectory_tensor()
    assert full.states[0, :3].tolist() == [0, 6, 11]  # padded width 5
    trajs.check(ds.mdp([1]))


def test_lattice_round_trip_and_tensors(tmp_path):
    ds = small_lattice()
    ds.save(tmp_path / "l.npz")
    back = load_dataset(tmp_path / "l.npz")
    assert isinstance(back, TTCLatticeDataset) and len(back) == 2
    assert back.action_names == ["x", "y"] and np.array_equal(back.extras["episode"], [0, 0])
    mdp = back.mdp()
    assert mdp.batch_size == 2 and mdp.n_states == 3 and mdp.n_actions == 2
    assert back.feature_tensor().shape == (2, 4, 3)
    assert back.trajectory_tensor().actions.tolist() == [[1, -1], [0, -1]]


@pytest.mark.parametrize(
    "change,message",
    [
        (dict(features=[np.zeros((2, 4, 5), np.float32)]), "passable masks for 1 maps"),
        (dict(feature_names=["a"], feature_units=None), "expected \\(1, H, W\\)"),
        (dict(feature_names=["a", "a"]), "duplicate feature names"),
        (dict(features=[np.zeros((2, 4, 5), np.int32), np.zeros((2, 3, 3), np.float32)]), "dtype int32"),
        (dict(features=[np.full((2, 4, 5), np.nan, np.float32), np.zeros((2, 3, 3), np.float32)]), "NaN"),
        (dict(features=[np.full((2, 4, 5), np.inf, np.float32), np.zeros((2, 3, 3), np.float32)]), "inf"),
        (dict(passable=[np.ones((4, 4), bool), np.ones((3, 3), bool)]), "passable has shape"),
        (dict(passable=[np.ones((4, 5), np.uint8), np.ones((3, 3), bool)]), "dtype uint8"),
        (dict(trajectories=[np.array([[0, 0], [0, 9]])], traj_map=[0]), "off map 0"),
        (dict(trajectories=[np.array([[0, 0], [-1, 0]])], traj_map=[0]), "off map 0"),
        (dict(trajectories=[np.array([[0, 1], [1, 2]])], traj_map=[0]), "impassable"),
        (dict(trajectories=[np.array([[0, 0], [2, 2]])], traj_map=[0]), "not allowed"),
        (dict(trajectories=[np.array([[0, 1], [1, 2]])], traj_map=[1], connectivity=4), "not allowed"),
        (dict(trajectories=[np.array([[0, 0]])], traj_map=[5]), "names map 5"),
        (dict(trajectories=[np.zeros((0, 2), int)], traj_map=[0]), "non-empty"),
        (dict(trajectories=[np.array([[0.0, 0.0]])], traj_map=[0]), "dtype float64"),
        (dict(trajectories=[], traj_map=[]), "no trajectories"),
        (
            dict(
                features=[], passable=[], goals=None, true_reward=None, cell_size=[], origin=np.zeros((0, 2))
            ),
            "no maps",
        ),
        (dict(cell_size=[0.5, -1.0]), "cell_size"),
        (dict(origin=[[0.0, np.nan], [0, 0]]), "origin"),
        (dict(connectivity=6), "connectivity"),
        (dict(slip=1.5), "slip"),
        (dict(goals=[np.ones((4, 5), bool), np.zeros((3, 3), bool)]), "goal cell \\(1, 2\\) is impassable"),
        (dict(true_reward=[np.zeros((4, 5)), np.full((3, 3), np.nan)]), "true_reward"),
        (dict(actions=[np.array([8, 8, 8]), np.array([0, 0]), np.array([0])]), "does not lead"),
        (dict(actions=[np.array([12]), np.array([0]), np.array([0])]), "actions for 3 cells"),
        (dict(actions=[np.array([6, 3, 42]), np.array([2, -1]), np.array([0])]), "outside 0..8"),
    ],
)
def test_grid_validation_errors(change, message):
    with pytest.raises(DatasetError, match=message):
        small_grid(**change)


def test_goal_must_end_the_path():
    goals = [np.zeros((4, 5), bool), np.zeros((3, 3), bool)]
    goals[0][1, 1] = True
    with pytest.raises(DatasetError, match="continues after reaching goal"):
        small_grid(goals=goals)


def test_errors_name_the_file(tmp_path):
    path = tmp_path / "bad.npz"
    small_grid().save(path)
    z = dict(np.load(path))
    z["format_version"] = np.array(FORMAT_VERSION + 1)
    np.savez(path, **z)
    with pytest.raises(DatasetError, match=f"{path}: unknown format version"):
        load_dataset(path)
    z["format_version"] = np.array(FORMAT_VERSION)
    z["traj_cells"][4] = [0, 9]  # second trajectory, step 1, leaves map 1
    np.savez(path, **z)
    with pytest.raises(DatasetError, match=f"{path}: trajectory 1 step 1: cell \\(0, 9\\) is off map 1"):
        load_dataset(path)
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="not a readable"):
        load_dataset(tmp_path / "junk.npz")
    small_lattice().save(tmp_path / "lat.npz")
    with pytest.raises(DatasetError, match="not 'grid'"):
        GridDataset.load(tmp_path / "lat.npz")
    del z["traj_cells"]
    np.savez(path, **z)
    with pytest.raises(DatasetError, match="the array 'traj_cells' is missing"):
        load_dataset(path)


@pytest.mark.parametrize(
    "change,message",
    [
        (dict(node_features=np.full((2, 3, 4), np.nan, np.float32)), "finite"),
        (dict(feature_names=["f0"]), "feature names"),
        (dict(next_state=np.full((2, 3, 2), 7)), "outside 0..2"),
        (dict(available=np.zeros((2, 3, 2), bool)), "no available action"),
        (dict(trajectories=[np.array([0, 1]), np.array([0])]), "does not lead"),
        (dict(trajectories=[np.array([2, 0]), np.array([0])], actions=None), "continues after terminal"),
        (dict(trajectories=[np.array([1, 0]), np.array([0])], actions=None), "not reachable"),
        (dict(actions=[np.array([5]), np.array([0])]), "not available"),
        (dict(traj_map=[0, 3]), "names lattice 3"),
        (dict(trajectories=[], traj_map=[], actions=[]), "no decisions"),
        (dict(extras={"episode": np.zeros(5)}), "extra 'episode'"),
    ],
)
def test_lattice_validation_errors(change, message):
    with pytest.raises(DatasetError, match=message):
        small_lattice(**change)
