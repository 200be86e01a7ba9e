"""Named errors everywhere a user can reach: damaged or foreign checkpoints, exported models fed
unnamed or wrong features, broken exports, huge images, empty batches, all-obstacle maps."""

import json
import shutil
import subprocess

import numpy as np
import onnx
import pytest
import torch
from PIL import Image

from deep_irl.app.common import load_trained
from deep_irl.app.config import ConfigError
from deep_irl.export.loader import FeatureMismatchError, ModelFileError, ModelOutputError, load_reward_model
from deep_irl.io.ros_map import RosMapError, read_image_quanta
from deep_irl.rewards import CellMLP
from deep_irl.testing.faults import file_hashes, train_command, truncate_file
from deep_irl.training.checkpoint import CheckpointError, save_checkpoint


def damaged_checkpoints(run_dir, tmp_path):
    """name -> (path of a damaged copy of the run's last checkpoint, what the error must say)."""
    src = run_dir / "checkpoints" / "last.safetensors"
    out = {}
    for name in ("empty", "truncated", "random bytes", "export weights", "other model"):
        p = tmp_path / f"{name.replace(' ', '_')}.safetensors"
        if name == "empty":
            p.write_bytes(b"")
            out[name] = (p, "the checkpoint is empty (0 bytes)")
        elif name == "truncated":
            shutil.copy(src, p)
            truncate_file(p, 0.7)
            out[name] = (p, "not a readable safetensors checkpoint")
        elif name == "random bytes":
            p.write_bytes(np.random.default_rng(1).bytes(4096))
            out[name] = (p, "not a readable safetensors checkpoint")
        elif name == "export weights":
            from safetensors.torch import save_file

            save_file({"w": torch.zeros(2)}, str(p), metadata={"deep_irl.model_card": "{}"})
            out[name] = (p, "not a deep-irl checkpoint (no 'deep_irl' metadata")
        else:  # a checkpoint of another network (hidden 8), named as the run's config says
            from safetensors import safe_open

            with safe_open(str(src), framework="pt") as f:
                meta = json.loads(f.metadata()["deep_irl"])
            save_checkpoint(p, CellMLP(6, hidden=8, depth=2, output="negative"), config=meta["config"])
            out[name] = (
                p,
                "holds another model's weights than the CellMLP wanted here (hidden.0.weight: file (8, 6) vs model (32, 6)",
            )
    return out


@pytest.mark.parametrize("damage", ["empty", "truncated", "random bytes", "export weights", "other model"])
def test_a_damaged_or_foreign_checkpoint_names_the_file(finished_run, tmp_path, damage):
    path, message = damaged_checkpoints(finished_run, tmp_path)[damage]
    before = file_hashes(tmp_path), file_hashes(finished_run)
    with pytest.raises(CheckpointError) as e:
        load_trained(path, 6)
    assert str(path) in str(e.value) and message in str(e.value), str(e.value)
    assert (file_hashes(tmp_path), file_hashes(finished_run)) == before  # a refused load changes no file


def test_a_checkpoint_trained_on_other_channels_is_refused(finished_run):
    names = ["road", "path", "grass", "water", "dist_water", "dist_building"]  # two swapped
    with pytest.raises(CheckpointError, match="trained on the feature channels") as e:
        load_trained(finished_run, 6, feature_names=names)
    assert "last.safetensors" in str(e.value) and "'dist_building', 'dist_water'" in str(e.value)


def test_eval_and_export_commands_exit_2_on_a_damaged_checkpoint(run_copy):
    truncate_file(run_copy / "checkpoints" / "last.safetensors", 0.5)
    before = file_hashes(run_copy)
    for module in ("deep_irl.app.evaluate", "deep_irl.app.export"):
        cmd = train_command()[:2] + [module, f"ckpt={run_copy}"]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=run_copy.parent)
        assert out.returncode == 2, out.stdout[-2000:] + out.stderr[-2000:]
        assert f"{run_copy / 'checkpoints' / 'last.safetensors'}: not a readable safetensors checkpoint" in (
            out.stdout + out.stderr
        )
    assert file_hashes(run_copy) == before


def test_export_names_a_damaged_metrics_file(run_copy):
    from deep_irl.app.export import export_run

    (run_copy / "metrics.json").write_text('{"metrics": ')
    with pytest.raises(ConfigError, match="metrics.json: not a deep-irl metrics file"):
        export_run(run_copy)


def test_plain_arrays_need_feature_names_or_strict_false(exported):
    m = load_reward_model(exported)
    x = np.random.default_rng(0).random((3, 5, 6)).astype(np.float32)
    passable = np.ones((5, 6), bool)
    with pytest.raises(FeatureMismatchError, match="pass feature_names= .* \\['road', 'grass', 'dist'\\]"):
        m.cost(x, passable)  # the README's old call form: channel order unknown
    with pytest.raises(FeatureMismatchError, match="differ from the model card"):
        m.cost(x, passable, feature_names=["grass", "road", "dist"])
    named = m.cost(x, passable, feature_names=["road", "grass", "dist"])
    assert np.array_equal(named, m.cost(x, passable, strict=False)) and np.isfinite(named).all()


@pytest.mark.parametrize(
    "features,passable,message",
    [
        (np.zeros((0, 3, 5, 6), np.float32), None, "empty features"),
        (np.zeros((3, 0, 6), np.float32), None, "empty features"),
        (np.zeros((3, 5, 6), np.float32), np.zeros((5, 6), bool), "a map has no passable cell"),
        (np.zeros((3, 5, 6), np.float32), np.ones((4, 6), bool), "passable (4, 6) does not match"),
    ],
)
def test_empty_batches_and_all_obstacle_maps_are_clear_errors(exported, features, passable, message):
    m = load_reward_model(exported)
    with pytest.raises(FeatureMismatchError) as e:
        m.cost(features, passable, strict=False)
    assert message in str(e.value) and str(exported) in str(e.value)


def test_a_broken_export_raises_instead_of_returning_nan(exported, tmp_path):
    model = onnx.load(str(exported / "reward.onnx"))
    init = next(t for t in model.graph.initializer if t.data_type == onnx.TensorProto.FLOAT and len(t.dims))
    arr = onnx.numpy_helper.to_array(init).copy()
    arr[...] = np.nan
    init.CopyFrom(onnx.numpy_helper.from_array(arr, init.name))
    onnx.save(model, str(tmp_path / "reward.onnx"))
    m = load_reward_model(tmp_path)
    with pytest.raises(ModelOutputError, match="NaN/inf rewards for finite features"):
        m.predict(np.zeros((3, 5, 6), np.float32), strict=False)


@pytest.mark.parametrize("content", [b"", b"not onnx at all", "truncated"])
def test_a_damaged_onnx_file_is_named(exported, tmp_path, content):
    if content == "truncated":
        shutil.copy(exported / "reward.onnx", tmp_path / "reward.onnx")
        truncate_file(tmp_path / "reward.onnx", 0.5)
    else:
        (tmp_path / "reward.onnx").write_bytes(content)
    with pytest.raises(ModelFileError, match="not a readable ONNX model") as e:
        load_reward_model(tmp_path)
    assert str(tmp_path / "reward.onnx") in str(e.value)


def test_an_image_beyond_the_pixel_limit_is_refused_before_decoding(tmp_path):
    path = tmp_path / "map.png"
    Image.fromarray(np.zeros((60, 80), np.uint8)).save(path)
    with pytest.raises(RosMapError, match="80 x 60 = 4800 pixels, more than the limit of 1000") as e:
        read_image_quanta(path, max_pixels=1000)
    assert str(path) in str(e.value) and "max_pixels=4800" in str(e.value)
    rgb, _ = read_image_quanta(path, max_pixels=4800)  # raised: read
    assert rgb.shape == (60, 80, 3)
    assert Image.MAX_IMAGE_PIXELS is not None  # PIL's own guard is back in place
