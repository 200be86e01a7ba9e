"""The training app: every experiment's config composes, a short run through the Hydra app writes
its run directory, resume continues exactly, the apprenticeship baseline runs, deep-irl-eval
reads the checkpoint back."""

import json
import os
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
from omegaconf import OmegaConf, open_dict
from safetensors.torch import load_file

from deep_irl.training.train import CONF_DIR, PROJECT_ROOT, train

EXPERIMENTS = sorted(f[:-5] for f in os.listdir(os.path.join(CONF_DIR, "experiment")) if f.endswith(".yaml"))


def make_cfg(tmp_path, *overrides, name="train"):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name=name, overrides=list(overrides))
    GlobalHydra.instance().clear()
    if name == "train":
        with open_dict(cfg):
            cfg.paths.run_dir = str(tmp_path)
    return cfg


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_and_builds_its_model(tmp_path, experiment):
    cfg = make_cfg(tmp_path, f"experiment={experiment}")
    assert cfg.experiment_name == experiment
    OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves
    assert (PROJECT_ROOT / cfg.data.path).exists(), f"{experiment}: dataset {cfg.data.path} is missing"
    model = instantiate(cfg.model, in_channels=4)
    assert isinstance(model, torch.nn.Module)


def test_debug_preset_applies_to_any_experiment(tmp_path):
    cfg = make_cfg(tmp_path, "experiment=objectworld", "debug=fast")
    assert cfg.trainer.steps == 4 and cfg.data.max_maps == 12 and cfg.data.path.endswith("objectworld.npz")


def test_short_run_through_the_hydra_app(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "deep_irl.training.train",
            "debug=fast",
            f"paths.output_dir={tmp_path}",
            "trainer.threads=1",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "held-out metrics:" in out.stdout and "tensorboard --logdir" in out.stdout
    (run,) = list((tmp_path / "train" / "navigation").iterdir())
    metrics = json.loads((run / "metrics.json").read_text())["metrics"]
    for key in ("test/nll", "test/success_rate", "test/mhd_cells", "val/visitation_l1"):
        assert key in metrics
    assert (run / "config.yaml").exists() and (run / "checkpoints" / "last.safetensors").exists()
    assert list((run / "tb").glob("events.out.tfevents.*"))
    # the run directory is Hydra's (from HydraConfig), not the working directory
    assert not (tmp_path / "metrics.json").exists()

    # deep-irl-eval reads the checkpoint back and reproduces the run's own test metrics
    ev = subprocess.run(
        [
            sys.executable,
            "-m",
            "deep_irl.eval.cli",
            f"ckpt={run}",
            "split=test",
            f"hydra.run.dir={tmp_path}/ev",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert ev.returncode == 0, ev.stderr[-3000:]
    res = json.loads((run / "eval_test.json").read_text())
    assert abs(res["nll"] - metrics["test/nll"]) < 1e-4
    assert abs(res["success_rate"] - metrics["test/success_rate"]) < 1e-9


def test_resume_continues_to_the_same_result(tmp_path):
    common = [
        "experiment=objectworld",
        "debug=fast",
        "trainer.steps=6",
        "trainer.checkpoint_every=3",
        "trainer.eval_every=0",
        "trainer.image_every=0",
        "logger.enabled=false",
        "trainer.eval_train=false",
    ]
    full = make_cfg(tmp_path / "full", *common)
    train(full)
    part = make_cfg(tmp_path / "part", *common)
    with open_dict(part):
        part.trainer.steps = 3  # "interrupted" after 3 steps
    train(part)
    with open_dict(part):
        part.trainer.steps = 6
        part.trainer.resume = True
    metrics, _ = train(part)
    assert metrics["steps"] == 6
    a = load_file(str(tmp_path / "full" / "checkpoints" / "last.safetensors"))
    b = load_file(str(tmp_path / "part" / "checkpoints" / "last.safetensors"))
    for k in a:
        if k.startswith(("model.", "optim.")):
            assert torch.equal(a[k], b[k]), k


def test_apprenticeship_baseline_runs_in_the_same_app(tmp_path):
    cfg = make_cfg(
        tmp_path,
        "experiment=objectworld",
        "debug=fast",
        "model=linear",
        "trainer.algorithm=apprenticeship",
        "trainer.apprenticeship.iterations=3",
        "logger.enabled=false",
    )
    metrics, objs = train(cfg)
    assert "test/evd" in metrics and metrics["test/evd"] >= 0
    assert len(objs["history"]) >= 2
    assert float(objs["model"].linear.weight.detach().norm()) == pytest.approx(1.0, rel=1e-5)
    with pytest.raises(ValueError, match="LinearReward"):
        train(
            make_cfg(
                tmp_path / "x",
                "experiment=objectworld",
                "debug=fast",
                "model=cell_mlp",
                "trainer.algorithm=apprenticeship",
                "logger.enabled=false",
            )
        )


def test_lattice_irl_short_run_and_closed_loop_driving(tmp_path):
    cfg = make_cfg(
        tmp_path,
        "experiment=highway_lattice",
        "debug=fast",
        "data.max_maps=150",
        "trainer.steps=20",
        "trainer.batch_maps=16",
        "logger.enabled=false",
    )
    metrics, objs = train(cfg)
    assert (
        metrics["test/action_accuracy"] > 0.5 and metrics["test/nll"] < 1.6
    )  # log(5) = 1.61: better than uniform
    from deep_irl.data import load_dataset
    from deep_irl.eval import driving

    model = objs["model"]
    ds = load_dataset(PROJECT_ROOT / "data" / "highway.npz").subset(range(40))
    ranking = driving.reward_ranking(model, ds)
    assert set(ranking) >= {"risk", "lane", "speed"}
    assert all(-1 <= r["learned"] <= 1 for r in ranking.values())
    res = driving.closed_loop(model, episodes=1, seed=1000, baselines=("idle",))
    assert set(res) == {"learned", "idle"}
    for r in res.values():
        assert {"crash_rate", "mean_return", "mean_speed", "right_lane_share"} <= set(r)
