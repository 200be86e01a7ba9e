"""The training app: every experiment's config composes, a short run through the Hydra app writes
its run directory, resume continues exactly, the apprenticeship baseline runs, deep-irl-eval
reads the checkpoint back."""

import json
import os
import subprocess
import sys

import pytest
import torch
from omegaconf import OmegaConf, open_dict
from safetensors.torch import load_file

from deep_irl.app.common import CONF_DIR, instantiate_model, resolve_path
from deep_irl.app.config import ConfigError
from deep_irl.app.train import compose_config, run
from deep_irl.data import load_dataset

EXPERIMENTS = sorted(f[:-5] for f in os.listdir(os.path.join(CONF_DIR, "experiment")) if f.endswith(".yaml"))


def make_cfg(tmp_path, *overrides):
    return compose_config(overrides)


def train(cfg, run_dir):
    """The run as the app does it, into ``run_dir``: (metrics, objects)."""
    res = run(cfg, run_dir)
    return res.metrics, {
        "model": res.model,
        "problems": res.problems,
        "run_dir": res.run_dir,
        "history": res.history,
    }


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_and_builds_its_model(tmp_path, experiment):
    cfg = make_cfg(tmp_path, f"experiment={experiment}")
    assert cfg.experiment_name == experiment
    OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves
    assert resolve_path(cfg.data.path).exists(), f"{experiment}: dataset {cfg.data.path} is missing"
    extra = getattr(load_dataset(resolve_path(cfg.data.path)), "model_kwargs", {})  # a lattice's primitives
    model = instantiate_model(cfg.model, 4, extra)
    assert isinstance(model, torch.nn.Module)


def test_debug_preset_applies_to_any_experiment(tmp_path):
    cfg = make_cfg(tmp_path, "experiment=objectworld", "debug=fast")
    assert cfg.trainer.steps == 4 and cfg.data.max_maps == 12 and cfg.data.path.endswith("objectworld.npz")


def test_short_run_through_the_hydra_app(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "deep_irl.app.train",
            "debug=fast",
            "trainer.threads=1",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "held-out metrics:" in out.stdout and "tensorboard --logdir" in out.stdout
    # the default run directory is outputs/... under the current directory
    (run,) = list((tmp_path / "outputs" / "train" / "navigation").iterdir())
    metrics = json.loads((run / "metrics.json").read_text())["metrics"]
    for key in ("test/nll", "test/success_rate", "test/mhd_cells", "val/visitation_l1"):
        assert key in metrics
    assert (run / "config.yaml").exists() and (run / "checkpoints" / "last.safetensors").exists()
    (events,) = list((run / "tb").glob("events.out.tfevents.*"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = EventAccumulator(str(events)).Reload().Tags()["scalars"]
    # the final train-set evaluation has its own tag, apart from the per-step batch figure
    assert "final_train/visitation_l1" in tags and "train/visitation_l1" in tags, tags
    # the run directory is Hydra's (from HydraConfig), not the working directory
    assert not (tmp_path / "metrics.json").exists()

    # deep-irl-eval reads the checkpoint back and reproduces the run's own test metrics
    ev = subprocess.run(
        [
            sys.executable,
            "-m",
            "deep_irl.app.evaluate",
            f"ckpt={run.relative_to(tmp_path)}",  # a path relative to the current directory
            "split=test",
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
        "trainer.lr_schedule=constant",  # cosine depends on trainer.steps, which the test changes
    ]
    full = make_cfg(tmp_path / "full", *common)
    train(full, tmp_path / "full")
    part = make_cfg(tmp_path / "part", *common)
    with open_dict(part):
        part.trainer.steps = 3  # "interrupted" after 3 steps
    train(part, tmp_path / "part")
    with open_dict(part):
        part.trainer.steps = 6
        part.trainer.resume = True
    metrics, _ = train(part, tmp_path / "part")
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
        # whole trajectories: the world presets plan demonstrations as prefixes (align=start)
        "planner.align=end",
        "planner.horizon=demos",
        "planner.gamma=null",
    )
    with pytest.raises(ConfigError, match="planner.align=start"):
        train(
            make_cfg(
                tmp_path / "p",
                "experiment=objectworld",
                "debug=fast",
                "model=linear",
                "trainer.algorithm=apprenticeship",
            ),
            tmp_path / "p",
        )
    metrics, objs = train(cfg, tmp_path)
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
                "planner.align=end",
                "planner.horizon=demos",
                "planner.gamma=null",
            ),
            tmp_path / "x",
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
    metrics, objs = train(cfg, tmp_path)
    assert (
        metrics["test/action_accuracy"] > 0.5 and metrics["test/nll"] < 1.6
    )  # log(5) = 1.61: better than uniform
    from deep_irl.data import load_dataset
    from deep_irl.eval import driving

    model = objs["model"]
    ds = load_dataset(resolve_path("pkg://datasets/highway.npz")).subset(range(40))
    ranking = driving.reward_ranking(model, ds)
    assert set(ranking) >= {"risk", "lane", "speed"}
    assert all(-1 <= r["learned"] <= 1 for r in ranking.values())
    res = driving.closed_loop(model, episodes=1, seed=1000, baselines=("idle",))
    assert set(res) == {"learned", "idle"}
    for r in res.values():
        assert {"crash_rate", "mean_return", "mean_speed", "right_lane_share"} <= set(r)


def test_notebook_api_trains_with_the_same_progress_lines(tmp_path, capsys, monkeypatch):
    import logging

    import deep_irl

    monkeypatch.chdir(tmp_path)
    for h in list(logging.getLogger("deep_irl").handlers):  # a fresh interpreter has none
        logging.getLogger("deep_irl").removeHandler(h)
    result = deep_irl.train(["debug=fast", "trainer.threads=1", "logger.enabled=false"], run_dir="nb")
    out = capsys.readouterr().out
    assert "step 4/4 loss" in out and "held-out metrics:" in out and "run directory:  nb" in out
    assert (
        result.run_dir == tmp_path / "nb" and (tmp_path / "nb" / "checkpoints" / "last.safetensors").exists()
    )
    assert "test/success_rate" in result.metrics and isinstance(result.model, torch.nn.Module)
    assert result.metrics["train_demos"] == len(result.problems["train"].demos) > 0


def test_checkpoints_respect_the_umask(tmp_path):
    import os
    import stat

    from deep_irl.rewards import LinearReward
    from deep_irl.training.checkpoint import save_checkpoint

    old = os.umask(0o022)
    try:
        save_checkpoint(tmp_path / "c.safetensors", LinearReward(3))
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "c.safetensors").stat().st_mode)
    assert mode == 0o644, oct(mode)  # group and others may read, as with any file the user writes
    assert [p.name for p in tmp_path.iterdir()] == ["c.safetensors"]  # no temporary left


def test_conv_with_pointwise_layers_and_context_dropout_trains_through_the_app(tmp_path):
    """The conv options reach the model through the config and train (docs/results.md, "conv on
    BinaryWorld")."""
    cfg = make_cfg(
        tmp_path,
        "debug=fast",
        "model=conv",
        "model.pointwise=2",
        "model.context_dropout=0.25",
        "logger.enabled=false",
    )
    metrics, objs = train(cfg, tmp_path / "run")
    assert objs["model"].pointwise == 2 and objs["model"].context_dropout == 0.25
    assert torch.isfinite(torch.tensor(metrics["test/nll"])) and metrics["steps"] == 4
    with pytest.raises(ConfigError, match="context_dropout"):
        run(make_cfg(tmp_path, "debug=fast", "model=conv", "model.context_dropout=1.5"), tmp_path / "bad")
