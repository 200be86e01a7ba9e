"""Export for planners: ONNX equals torch, the model card round-trips, the loader rejects
mismatched features, cost maps come out, and the README's train-export-plan lines run."""

import json
import subprocess
import sys

import numpy as np
import onnx
import pytest
import torch
from safetensors import safe_open
from test_training import make_cfg, train

from deep_irl import load_reward_model
from deep_irl.app.common import load_trained, resolve_path
from deep_irl.app.export import export_run
from deep_irl.data import load_dataset
from deep_irl.export.loader import FeatureMismatchError
from deep_irl.export.onnx_model import CARD_KEY, export_model
from deep_irl.rewards import CellMLP


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    train(make_cfg(root, "debug=fast", "model=conv", "logger.enabled=false"), root)
    return root


@pytest.fixture(scope="module")
def lattice_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("lattice")
    train(
        make_cfg(
            root, "experiment=highway_lattice", "debug=fast", "data.max_maps=150", "logger.enabled=false"
        ),
        root,
    )
    return root


def test_onnx_equals_torch_on_several_map_sizes(grid_run, tmp_path):
    card = export_run(grid_run, tmp_path / "export")
    model, _ = load_trained(grid_run, card["input"]["channels"])
    exported = load_reward_model(tmp_path / "export")
    rng = np.random.default_rng(0)
    for shape in [(1, 6, 5, 5), (3, 6, 32, 32), (2, 6, 17, 41), (1, 6, 64, 48)]:
        x = rng.normal(size=shape).astype(np.float32) * 3
        ref = model(torch.from_numpy(x)).detach().numpy()
        assert np.abs(exported.predict(x, exported.feature_names) - ref).max() < 1e-5, shape
    # an unbatched map gives an unbatched reward
    assert exported.predict(x[0], strict=False).shape == (64, 48)


def test_lattice_model_exports_with_a_dynamic_node_count(lattice_run, tmp_path):
    card = export_run(lattice_run, tmp_path / "export")
    assert card["map"]["kind"] == "lattice" and card["map"]["action_names"][1] == "IDLE"
    model, _ = load_trained(lattice_run, card["input"]["channels"])
    exported = load_reward_model(tmp_path / "export" / "reward.onnx")
    for nodes in (90, 120, 7):
        x = np.random.default_rng(nodes).random((2, 12, nodes)).astype(np.float32)
        assert (
            np.abs(exported.predict(x, strict=False) - model(torch.from_numpy(x)).detach().numpy()).max()
            < 1e-5
        )


def test_model_card_round_trips_and_says_what_a_consumer_needs(grid_run, tmp_path):
    card = export_run(grid_run, tmp_path / "e")
    on_disk = json.loads((tmp_path / "e" / "model_card.json").read_text())
    in_onnx = {p.key: p.value for p in onnx.load(str(tmp_path / "e" / "reward.onnx")).metadata_props}
    with safe_open(str(tmp_path / "e" / "weights.safetensors"), framework="pt") as f:
        in_weights = json.loads(f.metadata()[CARD_KEY])
    assert on_disk == card == json.loads(in_onnx[CARD_KEY]) == in_weights
    assert load_reward_model(tmp_path / "e").card == card
    assert card["input"]["feature_names"] == ["road", "path", "grass", "water", "dist_building", "dist_water"]
    assert card["input"]["feature_units"] == ["1", "1", "1", "1", "m", "m"]
    assert len(card["input"]["normalisation"]["mean"]) == 6 and card["input"]["normalisation"]["inside_graph"]
    assert card["map"]["cell_size_m"] == 0.5 and card["reward_to_cost"]["formula"] == "cost = -reward"
    assert card["training"]["data_sha256"] and card["provenance"]["reproduce"].startswith("deep-irl-train")
    assert card["training"]["trained_on_demonstrations"] > 0 and card["training"]["trained_on_maps"] > 0
    assert card["input"]["feature_extraction"] is None  # a procedural world, not a ROS map
    assert "test/success_rate" in card["training"]["metrics"]
    assert (tmp_path / "e" / "config.yaml").exists()


def test_loader_rejects_mismatched_features(grid_run, tmp_path):
    export_run(grid_run, tmp_path / "e")
    m = load_reward_model(tmp_path / "e")
    with pytest.raises(FeatureMismatchError, match="5 channels, the model card expects 6"):
        m.predict(np.zeros((1, 5, 8, 8), np.float32))
    with pytest.raises(FeatureMismatchError, match="differ from the model card"):
        m.predict(np.zeros((6, 8, 8), np.float32), feature_names=["a", "b", "c", "d", "e", "f"])
    with pytest.raises(FeatureMismatchError, match="finite"):
        m.predict(np.full((6, 8, 8), np.nan, np.float32), strict=False)
    with pytest.raises(FeatureMismatchError, match="must be"):
        m.predict(np.zeros((8, 8), np.float32))
    names = m.feature_names
    assert m.predict(np.zeros((6, 8, 8), np.float32), feature_names=names).shape == (8, 8)
    cost = m.cost(np.zeros((6, 8, 8), np.float32), np.eye(8, dtype=bool), feature_names=names)
    assert np.isinf(cost[0, 1]) and np.all(cost[np.eye(8, dtype=bool)] > 0)


def test_card_records_every_override_of_the_run(tmp_path):
    """provenance.reproduce is the exact command: a run with model=linear and its own data file."""
    import shutil

    shutil.copy(resolve_path("pkg://datasets/objectworld.npz"), tmp_path / "mine.npz")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "deep_irl",
            "train",
            "experiment=objectworld",
            "model=linear",
            "data.path=mine.npz",
            "debug=fast",
            "trainer.threads=1",
            "hydra.run.dir=r",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    card = export_run(tmp_path / "r")
    assert card["provenance"]["reproduce"] == (
        "deep-irl-train experiment=objectworld model=linear data.path=mine.npz debug=fast trainer.threads=1"
    )
    assert card["model"]["class"] == "LinearReward"
    assert card["training"]["data"] == str(tmp_path / "mine.npz")  # absolute: valid from any folder
    ds = load_dataset(tmp_path / "mine.npz").subset(range(12))
    assert card["training"]["trained_on_demonstrations"] < len(ds)  # the train split only


def test_costmap_extracts_features_as_the_card_says():
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from deep_irl.app.config import ConfigError
    from deep_irl.app.costmap import extraction_settings

    card = {
        "input": {"feature_extraction": {"source": "ros_map", "distance_clip": 2.5, "unknown_passable": True}}
    }
    model = SimpleNamespace(card=card)
    cfg = OmegaConf.create({"distance_clip": None, "unknown_passable": None, "extra_layers": {}})
    assert extraction_settings(cfg, model) == {
        "distance_clip": 2.5,
        "unknown_passable": True,
        "extra_layers": {},
    }
    cfg.distance_clip = 1.0  # the command line wins
    assert extraction_settings(cfg, model)["distance_clip"] == 1.0
    card["input"]["feature_extraction"]["extra_layers"] = {"slope": "train_slope.png"}
    with pytest.raises(ConfigError, match="extra_layers"):
        extraction_settings(cfg, model)


def test_export_library_takes_a_model_and_its_dataset(tmp_path, capfd):
    """deep_irl.export needs no run and no config: a model and the dataset of its features. It
    prints none of torch.onnx's progress or warnings, and its files respect the umask."""
    import os
    import stat

    import deep_irl.export

    assert deep_irl.export.export_model is export_model  # the documented library call
    ds = load_dataset(resolve_path("pkg://datasets/navigation.npz")).subset(range(2))
    model = CellMLP(len(ds.feature_names), hidden=8, depth=1)
    model.fit_normalization(ds.feature_tensor(), ds.mdp().state_mask)
    capfd.readouterr()
    old = os.umask(0o027)
    try:
        card = export_model(model, ds, tmp_path / "lib", training={"note": "untrained"})
    finally:
        os.umask(old)
    printed = capfd.readouterr()
    assert "torch.onnx" not in printed.out + printed.err and "Warning" not in printed.err, printed
    for f in (tmp_path / "lib").iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o640, (f.name, oct(f.stat().st_mode))
    assert card["training"] == {"note": "untrained"} and card["input"]["feature_names"] == list(
        ds.feature_names
    )
    m = onnx.load(str(tmp_path / "lib" / "reward.onnx"))
    lowest = onnx.helper.find_min_ir_version_for(list(m.opset_import), ignore_unknown=True)
    assert m.ir_version == lowest == card["onnx"]["ir_version"] == 8, (m.ir_version, list(m.opset_import))
    x = ds.features[0][None].astype(np.float32)
    ref = model(torch.from_numpy(x)).detach().numpy()
    assert np.abs(load_reward_model(tmp_path / "lib").predict(x, ds.feature_names) - ref).max() < 1e-5
    assert not (tmp_path / "lib" / "config.yaml").exists()  # no config given, none written


def test_readme_train_export_plan_lines_run(tmp_path):
    """The README's four lines (shortened run), end to end from a folder of the user's, with
    relative paths: a cost map and a PNG come out, all inside the run directory."""

    def sh(*args):
        res = subprocess.run(list(args), capture_output=True, text=True, cwd=tmp_path, timeout=300)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
        return res.stdout

    py = sys.executable
    sh(py, "-m", "deep_irl", "train", "debug=fast", "trainer.threads=1", "hydra.run.dir=outputs/quickstart")
    out = sh(py, "-m", "deep_irl", "export", "ckpt=outputs/quickstart")
    assert "outputs/quickstart/export/reward.onnx" in out
    out = sh(
        py,
        "-m",
        "deep_irl",
        "costmap",
        "export=outputs/quickstart/export",
        "features=pkg://datasets/navigation.npz",
        "map_index=0",
    )
    stem = tmp_path / "outputs" / "quickstart" / "costmaps" / "navigation_map0"
    assert "outputs/quickstart/costmaps/navigation_map0.yaml" in out  # it prints the paths it wrote
    for suffix in (".npy", ".pgm", ".yaml"):
        assert stem.with_suffix(suffix).exists()
    # nothing stray in the user's folder: the run directory holds everything
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outputs"]
    ds = load_dataset(resolve_path("pkg://datasets/navigation.npz"))
    cells = ds.trajectories[int(np.flatnonzero(ds.traj_map == 0)[0])]  # an expert path on map 0
    (r0, c0), (r1, c1) = cells[0], cells[-1]
    sh(
        py,
        "-m",
        "deep_irl",
        "plan",
        "costmap=outputs/quickstart/costmaps/navigation_map0.yaml",
        f"start=[{r0},{c0}]",
        f"goal=[{r1},{c1}]",
        "out=outputs/quickstart/plan.png",
    )
    assert (tmp_path / "outputs" / "quickstart" / "plan.png").stat().st_size > 1000
