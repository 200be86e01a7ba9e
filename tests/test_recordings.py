"""deep-irl-data: a robot's own files (a map_server map, CSV recordings, ROS 1 / ROS 2 bags, a
Nav2-format primitive file with Nav2's pose spacing) become validated datasets, with what was
truncated or dropped said; data.primitives= drives a car dataset's paths with another file."""

import numpy as np
import pytest
import torch

from deep_irl.app.dataset import run_dataset
from deep_irl.app.train import compose_config
from deep_irl.data import DatasetError, load_dataset
from deep_irl.io.recordings import find_recordings
from deep_irl.io.ros_map import RosMapError, cell_to_world
from deep_irl.mdp import StateLatticeMDP, generate_primitives, read_primitives
from deep_irl.testing.nav2_like import write_nav2_like
from deep_irl.testing.recordings import lattice_drive, write_bag, write_csv, write_map

H, W, RES, ORIGIN = 24, 36, 0.1, (1.0, -2.0)


def _map():
    p = np.ones((H, W), dtype=bool)
    p[8:16, 14:20] = False
    return p


def _world(cells):
    r = np.array([c[0] for c in cells])
    c = np.array([c[1] for c in cells])
    x, y = cell_to_world(r, c, RES, ORIGIN, (H, W))
    return np.stack([x, y, np.zeros_like(x)], 1)


def _build(tmp_path, monkeypatch, *overrides):
    monkeypatch.chdir(tmp_path)
    return run_dataset(compose_config(list(overrides), name="dataset"))


def test_grid_dataset_from_csv_and_bags_says_what_it_truncated_and_dropped(tmp_path, monkeypatch, capsys):
    write_map(tmp_path / "maps", _map(), RES, ORIGIN, "site")
    write_csv(tmp_path / "drives" / "a.csv", _world([(20, 2), (20, 10), (20, 30), (4, 30)]))
    write_csv(tmp_path / "drives" / "b.csv", _world([(3, 3), (3, 25), (3, 33), (3, 25)]))  # back to its end
    write_csv(tmp_path / "drives" / "c.csv", _world([(12, 2), (12, 30)]))  # through the block
    write_bag(tmp_path / "drives" / "d", _world([(22, 2), (22, 20), (18, 33)]))  # ROS 2 folder
    write_bag(
        tmp_path / "drives" / "e.bag",
        _world([(2, 2), (2, 12)]),
        ros1=True,
        msgtype="geometry_msgs/msg/PoseStamped",
    )
    with pytest.raises(RosMapError, match=r"c\.csv: the segment .* crosses impassable cell \(12, 14\)"):
        _build(tmp_path, monkeypatch, "map=maps/site.yaml", "recordings=[drives]", "out=data/site.npz")
    assert not (tmp_path / "data" / "site.npz").exists()
    summary = _build(
        tmp_path,
        monkeypatch,
        "map=maps/site.yaml",
        "recordings=[drives]",
        "out=data/site.npz",
        "invalid=drop",
    )
    out = capsys.readouterr().out
    assert "b.csv: 4 points -> 23 cells, truncated: it reaches its goal cell (3, 25) at step 22 of 38" in out
    assert "c.csv: dropped (invalid=drop)" in out and "crosses impassable cell (12, 14)" in out
    assert "recordings: 5 read, 4 kept (1 truncated at their goal), 1 dropped" in out
    assert summary["maps"] == 4 and summary["paths"] == 4 and summary["kind"] == "grid"
    ds = load_dataset(tmp_path / "data" / "site.npz")
    assert ds.meta["source"] == "ros_map" and ds.meta["map_entries"] == "one per path"
    assert [r["status"] for r in ds.meta["recordings"]] == ["kept", "truncated", "dropped", "kept", "kept"]
    assert tuple(ds.trajectories[1][-1]) == (3, 25) and len(ds.trajectories[1]) == 23
    assert np.all(ds.cell_size == RES) and np.allclose(ds.origin[0], ORIGIN)
    # every recorded point's cell is on its path (the bag's too), in single 8-connected moves
    assert tuple(ds.trajectories[2][0]) == (22, 2) and tuple(ds.trajectories[2][-1]) == (18, 33)
    assert all(np.abs(np.diff(t, axis=0)).max() == 1 for t in ds.trajectories)
    assert [p.name for p in find_recordings([tmp_path / "drives"])] == [
        "a.csv",
        "b.csv",
        "c.csv",
        "d",
        "e.bag",
    ]


def test_lattice_dataset_from_bags_with_nav2_spaced_primitives(tmp_path, monkeypatch, capsys):
    """A car's drives (a ROS 2 bag with 2 cm of noise, a ROS 1 bag, a CSV without yaw) snapped to
    a primitive file with Nav2's spacing (poses 1.05 cells apart) give back the exact path."""
    passable = _map()
    write_map(tmp_path / "maps", passable, RES, ORIGIN, "site")
    write_nav2_like(tmp_path / "output.json", headings=8, turning_radius=0.5, resolution=RES, spacing=0.105)
    prims = read_primitives(tmp_path / "output.json")
    steps, poses = lattice_drive(passable, prims, (0, 20, 3), (4, 30), ORIGIN)
    rng = np.random.default_rng(0)
    noisy = poses + np.c_[rng.normal(0, 0.02, (len(poses), 2)), rng.normal(0, 0.02, len(poses))]
    write_bag(tmp_path / "car" / "a", noisy)
    write_bag(tmp_path / "car" / "b.bag", poses, ros1=True)
    write_csv(tmp_path / "car" / "c.csv", poses)
    sideways = _world([(21, 2), (21, 8)]) + np.array([0.0, 0.0, 1.5707963])  # moving sideways
    write_csv(tmp_path / "car" / "d.csv", np.c_[sideways[:, :2], sideways[:, 2]], yaw=True)
    args = [
        "map=maps/site.yaml",
        "recordings=[car/*]",
        "out=car.npz",
        "primitives=output.json",
        "invalid=drop",
    ]
    summary = _build(tmp_path, monkeypatch, *args, "tolerance_m=0.1")
    out = capsys.readouterr().out
    assert "primitives output.json: 24 (ackermann, 8 headings" in out
    assert "d.csv: dropped (invalid=drop)" in out
    assert summary["paths"] == 3 and summary["kind"] == "lattice_paths"
    ds = load_dataset(tmp_path / "car.npz")
    for path in ds.paths:
        assert np.array_equal(path, steps)
    assert ds.meta["primitives_sha256"] == prims.sha256 and ds.meta["tolerance_m"] == 0.1
    errors = [r["snapping_error_m"] for r in ds.meta["recordings"] if r["status"] == "kept"]
    assert errors[0] < 0.05 and max(errors[1:]) < 1e-6
    # the map's resolution must be the primitives'
    write_nav2_like(tmp_path / "coarse.json", headings=8, turning_radius=1.0, resolution=0.5, spacing=0.5)
    with pytest.raises(RosMapError, match=r"the map's cells are 0.1 m but .*coarse.json is for 0.5 m cells"):
        _build(tmp_path, monkeypatch, *args[:3], "primitives=coarse.json")


def test_data_primitives_drives_the_paths_with_another_file(tmp_path):
    from deep_irl.data.worlds import make_car_lattice
    from deep_irl.data.worlds.car import car_primitives

    ds = make_car_lattice(2, 16, 2, (1, 2), seed=3)
    path = tmp_path / "car.npz"
    ds.save(path)
    more = generate_primitives(16, 1.0, 0.5, turns=(1, 2), reverse=True)  # a superset, in another order
    more.save(tmp_path / "more.json")
    back = load_dataset(path).with_primitives(read_primitives(tmp_path / "more.json"))
    assert len(back.primitives) == len(more) > len(car_primitives())
    for a, b in zip(ds.paths, back.paths, strict=True):
        assert np.array_equal(a[:, :3], b[:, :3])
        pa = ds.primitives.table[a[:-1, 0], a[:-1, 3]]
        pb = back.primitives.table[b[:-1, 0], b[:-1, 3]]
        assert np.array_equal(ds.primitives.end_offset[pa], back.primitives.end_offset[pb])
    generate_primitives(16, 1.0, 0.5, turns=(1,)).save(tmp_path / "forward.json")  # no reverse primitives
    with pytest.raises(
        DatasetError, match=r"path \d+ step \d+ drives primitive .*reversing.*forward.json does not have"
    ) as e:
        load_dataset(path).with_primitives(read_primitives(tmp_path / "forward.json"))
    assert e.value.settings == ("primitives",)
    generate_primitives(8, 1.0, 0.5).save(tmp_path / "eight.json")
    with pytest.raises(DatasetError, match="have 8 headings"):
        load_dataset(path).with_primitives(read_primitives(tmp_path / "eight.json"))


def test_a_map_of_dead_ends_says_no_pose_can_keep_driving():
    from deep_irl.data import PoseLatticeDataset

    prims = generate_primitives(8, 1.0, 0.5)
    passable = np.zeros((10, 12), dtype=bool)
    passable[5, 1:11] = True  # a one-cell corridor: a forward-only car cannot turn round in it
    assert StateLatticeMDP(torch.from_numpy(passable), prims).dead_end_maps() == [0]
    open_map = np.ones((10, 12), dtype=bool)
    with pytest.raises(
        DatasetError, match=r"map 1: no pose can keep driving: .* dead end .* 1 m turning radius"
    ):
        PoseLatticeDataset(
            features=[np.zeros((1, 10, 12), np.float32)] * 2,
            passable=[open_map, passable],
            feature_names=["x"],
            primitives=prims,
            paths=[np.array([[0, 5, 5, -1]])],
            traj_map=np.array([0]),
        )
