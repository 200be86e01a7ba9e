"""The training recipe: a learning-rate schedule that is a pure function of the step (so resume
stays exact), early stopping on the validation NLL, and reporting / exporting the best model."""

import json
import math

import pytest
import torch

from deep_irl.app.common import checkpoint_path
from deep_irl.app.train import compose_config, run
from deep_irl.training.loop import FitSettings, validations_since

FAST = [
    "experiment=objectworld",
    "debug=fast",
    "logger.enabled=false",
    "trainer.eval_train=false",
    "trainer.image_every=0",
]


def test_cosine_schedule_values():
    s = FitSettings(steps=11, batch_maps=1, lr=1.0, lr_schedule="cosine", lr_min_factor=0.1)
    assert s.lr_factor(0) == pytest.approx(1.0) and s.lr_factor(10) == pytest.approx(0.1)
    assert s.lr_factor(5) == pytest.approx(0.55)
    assert all(s.lr_factor(i) >= s.lr_factor(i + 1) for i in range(10))
    w = FitSettings(steps=10, batch_maps=1, lr=1.0, warmup_steps=4)
    assert [w.lr_factor(i) for i in range(5)] == [0.25, 0.5, 0.75, 1.0, 1.0]
    with pytest.raises(ValueError, match="lr_schedule"):
        FitSettings(steps=1, batch_maps=1, lr_schedule="step")


def test_validations_since():
    hist = [
        {"step": 1},
        {"step": 2, "val/nll": 3.0},
        {"step": 3},
        {"step": 4, "val/nll": 2.0},
        {"step": 6, "val/nll": 2.5},
    ]
    assert validations_since(hist, 4) == 1 and validations_since(hist, None) == 3


def test_cosine_schedule_resumes_exactly():
    """Stop an uninterrupted cosine run's state at step 3 (a copy taken by the checkpoint hook),
    continue it in a new loop: the weights at step 6 equal the uninterrupted run's."""
    import copy

    import numpy as np

    from deep_irl.app.common import resolve_path
    from deep_irl.data import Problem, load_dataset
    from deep_irl.rewards import CellMLP
    from deep_irl.training.loop import fit_maxent

    ds = load_dataset(resolve_path("pkg://datasets/objectworld.npz")).subset(range(4))
    problem = Problem(ds)
    settings = FitSettings(
        steps=6,
        batch_maps=2,
        objective="likelihood",
        lr=0.05,
        lr_schedule="cosine",
        warmup_steps=2,
        checkpoint_every=3,
        log_every=0,
    )
    torch.manual_seed(0)
    model = CellMLP(problem.n_channels, hidden=8, depth=1)
    model.fit_normalization(problem.features, problem.mdp.state_mask)
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    rng = np.random.default_rng(0)
    saved = {}

    def keep(step, history):
        if step == 3:
            saved.update(
                model=copy.deepcopy(model.state_dict()),
                opt=copy.deepcopy(opt.state_dict()),
                rng=copy.deepcopy(rng.bit_generator.state),
                torch=torch.get_rng_state(),
            )

    fit_maxent(model, opt, problem, settings, rng, checkpoint=keep)
    lrs = [settings.lr * settings.lr_factor(s) for s in range(6)]
    assert lrs[0] == pytest.approx(0.025) and lrs[1] == pytest.approx(0.05) and lrs[5] == pytest.approx(0.005)
    resumed = CellMLP(problem.n_channels, hidden=8, depth=1)
    resumed.load_state_dict(saved["model"])
    opt2 = torch.optim.Adam(resumed.parameters(), lr=123.0)  # whatever it holds, the schedule sets it
    opt2.load_state_dict(saved["opt"])
    rng2 = np.random.default_rng(0)
    rng2.bit_generator.state = saved["rng"]
    torch.set_rng_state(saved["torch"])
    fit_maxent(resumed, opt2, problem, settings, rng2, step=3)
    for k, v in model.state_dict().items():
        assert torch.equal(v, resumed.state_dict()[k]), k
    assert opt2.param_groups[0]["lr"] == pytest.approx(lrs[5])


def test_early_stopping_and_best_selection(tmp_path):
    cfg = compose_config(
        [
            *FAST,
            "trainer.steps=40",
            "trainer.eval_every=2",
            "trainer.early_stop_patience=2",
            "optim.lr=0.5",
            "trainer.diverge_patience=0",  # lr 0.5 overfits far past 2x the untrained NLL: not this test's rule
            "trainer.select=best",
            "trainer.checkpoint_every=10",
        ]
    )
    res = run(cfg, tmp_path / "r")
    vals = [(h["step"], h["val/nll"]) for h in res.history if "val/nll" in h]
    best_step, best_nll = min(vals, key=lambda v: v[1])
    stopped = res.metrics["steps"]
    assert stopped < 40  # a large learning rate overfits at once: validation NLL stops improving
    assert validations_since(res.history, best_step) == 2  # stopped after exactly `patience` worse ones
    assert res.metrics["selected"] == {
        "model": "best",
        "step": best_step,
        "checkpoint": str(tmp_path / "r" / "checkpoints" / "best.safetensors"),
    }
    assert res.metrics["val/nll"] == pytest.approx(best_nll, rel=1e-5)  # the reported model is the best one
    assert checkpoint_path(tmp_path / "r").name == "best.safetensors"  # export and eval take it too
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["metrics"]["selected"]["model"] == "best"
    assert math.isfinite(res.metrics["test/evd"])
