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
from test_training import make_cfg

from deep_irl import load_reward_model
from deep_irl.eval.cli import load_trained
from deep_irl.export.loader import FeatureMismatchError
from deep_irl.export.onnx_model import CARD_KEY, export_model
from deep_irl.training.train import PROJECT_ROOT, train


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    train(make_cfg(root, "debug=fast", "model=conv", "logger.enabled=false"))
    return root


@pytest.fixture(scope="module")
def lattice_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("lattice")
    train(
        make_cfg(
            root, "experiment=highway_lattice", "debug=fast", "data.max_maps=150", "logger.enabled=false"
        )
    )
    return root


def test_onnx_equals_torch_on_several_map_sizes(grid_run, tmp_path):
    card = export_model(grid_run, tmp_path / "export")
    model, _ = load_trained(grid_run, card["input"]["channels"])
    exported = load_reward_model(tmp_path / "export")
    rng = np.random.default_rng(0)
    for shape in [(1, 6, 5, 5), (3, 6, 32, 32), (2, 6, 17, 41), (1, 6, 64, 48)]:
        x = rng.normal(size=shape).astype(np.float32) * 3
        ref = model(torch.from_numpy(x)).detach().numpy()
        assert np.abs(exported.predict(x) - ref).max() < 1e-5, shape
    # an unbatched map gives an unbatched reward
    assert exported.predict(x[0]).shape == (64, 48)


def test_lattice_model_exports_with_a_dynamic_node_count(lattice_run, tmp_path):
    card = export_model(lattice_run, tmp_path / "export")
    assert card["map"]["kind"] == "lattice" and card["map"]["action_names"][1] == "IDLE"
    model, _ = load_trained(lattice_run, card["input"]["channels"])
    exported = load_reward_model(tmp_path / "export" / "reward.onnx")
    for nodes in (90, 120, 7):
        x = np.random.default_rng(nodes).random((2, 12, nodes)).astype(np.float32)
        assert np.abs(exported.predict(x) - model(torch.from_numpy(x)).detach().numpy()).max() < 1e-5


def test_model_card_round_trips_and_says_what_a_consumer_needs(grid_run, tmp_path):
    card = export_model(grid_run, tmp_path / "e")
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
    assert "test/success_rate" in card["training"]["metrics"]
    assert (tmp_path / "e" / "config.yaml").exists()


def test_loader_rejects_mismatched_features(grid_run, tmp_path):
    export_model(grid_run, tmp_path / "e")
    m = load_reward_model(tmp_path / "e")
    with pytest.raises(FeatureMismatchError, match="5 channels, the model card expects 6"):
        m.predict(np.zeros((1, 5, 8, 8), np.float32))
    with pytest.raises(FeatureMismatchError, match="differ from the model card"):
        m.predict(np.zeros((6, 8, 8), np.float32), feature_names=["a", "b", "c", "d", "e", "f"])
    with pytest.raises(FeatureMismatchError, match="finite"):
        m.predict(np.full((6, 8, 8), np.nan, np.float32))
    with pytest.raises(FeatureMismatchError, match="must be"):
        m.predict(np.zeros((8, 8), np.float32))
    names = m.feature_names
    assert m.predict(np.zeros((6, 8, 8), np.float32), feature_names=names).shape == (8, 8)
    cost = m.cost(np.zeros((6, 8, 8), np.float32), np.eye(8, dtype=bool))
    assert np.isinf(cost[0, 1]) and np.all(cost[np.eye(8, dtype=bool)] > 0)


def test_readme_train_export_plan_lines_run(tmp_path):
    """The README's four lines (shortened run), end to end: a PNG comes out."""
    run = tmp_path / "quick"
    cmds = [
        ["deep_irl.training.train", "debug=fast", f"paths.run_dir={run}", "trainer.threads=1"],
        ["deep_irl.export.cli", f"ckpt={run}", f"hydra.run.dir={tmp_path}/h1"],
    ]
    for c in cmds:
        if c[0] == "deep_irl.export.cli":
            code = "from deep_irl.export.cli import export_main; export_main()"
            args = [sys.executable, "-c", code, *c[1:]]
        else:
            args = [sys.executable, "-m", *c]
        res = subprocess.run(args, capture_output=True, text=True, cwd=PROJECT_ROOT, timeout=300)
        assert res.returncode == 0, res.stderr[-3000:]
    code = "from deep_irl.export.cli import costmap_main; costmap_main()"
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            f"export={run}/export",
            "features=data/navigation.npz",
            "map_index=0",
            f"out={run}/costmap",
            f"hydra.run.dir={tmp_path}/h2",
        ],
        capture_output=True,
        text=True,
        cwd=PROJECT_ROOT,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert (
        (run / "costmap.npy").exists() and (run / "costmap.pgm").exists() and (run / "costmap.yaml").exists()
    )
    from deep_irl.data import load_dataset

    ds = load_dataset(PROJECT_ROOT / "data" / "navigation.npz")
    cells = ds.trajectories[int(np.flatnonzero(ds.traj_map == 0)[0])]  # an expert path on map 0
    (r0, c0), (r1, c1) = cells[0], cells[-1]
    res = subprocess.run(
        [
            sys.executable,
            "scripts/plan_on_costmap.py",
            f"{run}/costmap.yaml",
            "--start",
            str(r0),
            str(c0),
            "--goal",
            str(r1),
            str(c1),
            "--out",
            f"{run}/plan.png",
        ],
        capture_output=True,
        text=True,
        cwd=PROJECT_ROOT,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:] + res.stdout[-3000:]
    assert (run / "plan.png").stat().st_size > 1000
