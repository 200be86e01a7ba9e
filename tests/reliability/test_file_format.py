"""The file format is exact: every damaged or wrong .npz fails with a DatasetError that names the
file and the array (or item), before anything is allocated where the header tells; the file on
disk is left as it was."""

import hashlib
import zipfile

import numpy as np
import pytest

from deep_irl.data import DatasetError, GridDataset, TTCLatticeDataset, load_dataset
from deep_irl.testing.faults import (
    declare_shape,
    flip_member_byte,
    read_arrays,
    tiny_grid,
    tiny_lattice,
    truncate_file,
    write_arrays,
)


def edit(**changes):
    """A damage that replaces (or, with None, removes) arrays of the saved file."""

    def damage(path):
        z = read_arrays(path)
        for k, v in changes.items():
            if v is None:
                z.pop(k)
            else:
                z[k] = v(z) if callable(v) else v
        write_arrays(path, z)

    return damage


def object_member(key):
    def damage(path):
        z = read_arrays(path)
        z[key] = np.array([{"a": 1}, None], dtype=object)  # np.savez pickles object arrays
        write_arrays(path, z)

    return damage


def offsets_short(z):
    off = z["traj_offsets"].copy()
    off[-1] -= 2  # the last two rows of traj_cells belong to no trajectory
    return off


def offsets_long(z):
    off = z["traj_offsets"].copy()
    off[-1] += 3
    return off


def offsets_down(z):
    off = z["traj_offsets"].copy()
    off[1], off[2] = off[2], off[1]
    return off


GRID_CASES = {
    "float traj_map": (
        edit(traj_map=np.array([0.0, 0.99999994, 1.0], np.float32)),
        "'traj_map' has dtype float32",
    ),
    "offsets leave rows unused": (edit(traj_offsets=offsets_short), "rows 20..21 belong to no sequence"),
    "offsets past the end": (
        edit(traj_offsets=offsets_long),
        "'traj_offsets' ends at 25 but 'traj_cells' has 22 rows",
    ),
    "offsets decrease": (
        edit(traj_offsets=offsets_down),
        "'traj_offsets' must start at 0 and never decrease",
    ),
    "negative map_shape": (edit(map_shape=np.array([[5, -2], [5, 6]])), "map_shape[0] = (5, -2) is outside"),
    "oversized map_shape": (edit(map_shape=np.array([[5, 6], [9, 6]])), "map_shape[1] = (9, 6) is outside"),
    "float map_shape": (edit(map_shape=np.array([[5.0, 6.0], [5.0, 6.0]])), "'map_shape' has dtype float64"),
    "float traj_cells": (edit(traj_cells=lambda z: z["traj_cells"] + 0.5), "'traj_cells' has dtype float64"),
    "bool traj_cells": (edit(traj_cells=lambda z: z["traj_cells"] > 0), "'traj_cells' has dtype bool"),
    "traj_cells (n, 3)": (edit(traj_cells=lambda z: np.zeros((22, 3), np.int64)), "expected (total, 2)"),
    "actions without offsets": (
        edit(actions=np.zeros(19, np.int64)),
        "the array 'action_offsets' is missing (the file has 'actions'",
    ),
    "offsets without actions": (
        edit(action_offsets=np.array([0, 6, 11, 19])),
        "the array 'actions' is missing (the file has 'action_offsets'",
    ),
    "non-JSON meta": (edit(meta_json=np.array("{generator: test")), "'meta_json' is not JSON"),
    "JSON list meta": (edit(meta_json=np.array("[1, 2]")), "'meta_json' holds a JSON list"),
    "damaged member": (lambda p: flip_member_byte(p, "features"), "array 'features' is damaged"),
    "terabyte header": (
        lambda p: declare_shape(p, "features", (100000, 3, 1000, 1000)),
        "'features' declares shape (100000, 3, 1000, 1000) (1.12e+03 GiB), more than the limit",
    ),
    "header beyond its data": (
        lambda p: declare_shape(p, "features", (2, 3, 50, 60)),
        "'features' declares shape (2, 3, 50, 60) (72000 bytes) but its member holds",
    ),
    "pickled objects": (object_member("traj_map"), "'traj_map' holds Python objects"),
    "misspelt key": (edit(goal=lambda z: z["goals"]), "unknown arrays 'goal' (did you mean 'goals'?)"),
    "uint8 passable": (edit(passable=lambda z: z["passable"].astype(np.uint8)), "'passable' has dtype uint8"),
    "integer features": (
        edit(features=lambda z: z["features"].astype(np.int32)),
        "'features' has dtype int32",
    ),
    "features vs names": (edit(feature_names=np.array(["a", "b"])), "expected (2, 2, H, W) for 2 maps of 2"),
    "goals of another size": (
        edit(goals=np.zeros((2, 4, 6), bool)),
        "'goals' has shape (2, 4, 6), expected (2, 5, 6)",
    ),
    "connectivity list": (
        edit(connectivity=np.array([8, 8])),
        "'connectivity' has shape (2,), expected a single",
    ),
    "string slip": (edit(slip=np.array("none")), "'slip' has dtype <U4"),
    "string format_version": (edit(format_version=np.array("1")), "'format_version' has dtype <U1"),
    "no feature channels": (
        edit(feature_names=np.array([], dtype=str), features=np.zeros((2, 0, 5, 6), np.float32)),
        "the dataset has no feature channels",
    ),
    "NaN true_reward": (
        edit(
            true_reward=lambda z: np.where(np.arange(6) == 2, np.nan, np.zeros((2, 5, 6))).astype(np.float32)
        ),
        "map 0: true_reward must be finite",
    ),
    "empty file": (lambda p: p.write_bytes(b""), "not a readable .npz dataset"),
    "truncated file": (lambda p: truncate_file(p, 0.6), "not a readable .npz dataset"),
    "random bytes": (
        lambda p: p.write_bytes(np.random.default_rng(0).bytes(3000)),
        "not a readable .npz dataset",
    ),
}

LATTICE_CASES = {
    "NaN lattice true_reward": (
        edit(true_reward=np.array([[0, np.nan, 0], [0, 0, 0]], np.float32)),
        "lattice 0: true_reward is nan at node 1",
    ),
    "float traj_nodes": (
        edit(traj_nodes=lambda z: z["traj_nodes"].astype(np.float64)),
        "'traj_nodes' has dtype float64",
    ),
    "float next_state": (
        edit(next_state=lambda z: z["next_state"].astype(np.float32)),
        "'next_state' has dtype float32",
    ),
    "offsets leave nodes unused": (edit(traj_offsets=np.array([0, 2, 3])), "rows 3..3 belong to no sequence"),
    "uint8 available": (
        edit(available=lambda z: z["available"].astype(np.uint8)),
        "'available' has dtype uint8",
    ),
    "extra of another length": (
        edit(extra_speed=np.zeros(5)),
        "'extra_speed' has shape (5,), expected (2, ...)",
    ),
}


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("case", list(GRID_CASES) + list(LATTICE_CASES))
def test_a_damaged_file_names_the_file_and_the_array(tmp_path, case):
    damage, message = GRID_CASES.get(case) or LATTICE_CASES[case]
    path = tmp_path / "data.npz"
    (tiny_lattice() if case in LATTICE_CASES else tiny_grid(true_reward=[np.zeros((5, 6))] * 2)).save(path)
    damage(path)
    before = sha(path)
    with pytest.raises(DatasetError) as e:
        load_dataset(path)
    assert str(path) in str(e.value) and message in str(e.value), str(e.value)
    assert sha(path) == before  # loading never writes


def test_the_size_limit_is_checked_before_reading_and_can_be_raised(tmp_path):
    path = tmp_path / "data.npz"
    tiny_grid().save(path)
    with pytest.raises(
        DatasetError,
        match="declares shape \\(2, 3, 5, 6\\) \\(720 bytes\\), more than the limit of 256 bytes",
    ) as e:
        load_dataset(path, max_array_bytes=256)
    assert "max_array_bytes" in str(e.value) and e.value.settings == ("max_array_gb",)
    from deep_irl.app.commands import user_message

    assert "data.max_array_gb" in user_message(e.value)  # the app names the config key
    assert load_dataset(path, max_array_bytes=1 << 20).n_maps == 2


def test_in_memory_indices_must_be_integers():
    with pytest.raises(DatasetError, match="traj_map has dtype float64, expected integers"):
        tiny_grid(traj_map=[0.0, 0.99999994, 1.0])
    with pytest.raises(DatasetError, match="map_group has dtype float64"):
        tiny_lattice(map_group=[0.5, 1.0])


def test_every_saved_file_reads_back_exactly(tmp_path):
    """The checks refuse nothing deep-irl writes (grid with actions, lattice with extras)."""
    ds = tiny_grid(actions=[np.full(6, -1), np.full(5, -1), np.full(8, -1)], map_group=[0, 1])
    ds.save(tmp_path / "g.npz")
    back = GridDataset.load(tmp_path / "g.npz")
    assert [len(a) for a in back.actions] == [6, 5, 8] and back.map_group.tolist() == [0, 1]
    lat = tiny_lattice(extras={"speed": np.array([1.0, 2.0])})
    lat.save(tmp_path / "l.npz")
    assert TTCLatticeDataset.load(tmp_path / "l.npz").extras["speed"].tolist() == [1.0, 2.0]
    with zipfile.ZipFile(tmp_path / "g.npz") as z:
        assert all(n.endswith(".npy") for n in z.namelist())
