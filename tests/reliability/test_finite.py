"""Finite or stop: NaN/inf never passes silently (planner input, training steps, checkpoints,
exports, predictions), and a diverging run exits non-zero with its finite checkpoints intact."""

import subprocess

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from deep_irl.data import Problem
from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import PlannerSpec, soft_value_iteration
from deep_irl.planning.checks import RewardError
from deep_irl.rewards import CellMLP
from deep_irl.testing.faults import TINY_RUN, file_hashes, tiny_grid, train_command
from deep_irl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from deep_irl.training.loop import FitSettings, TrainingDiverged, fit_maxent


def grid_mdp():
    passable = torch.ones(2, 4, 5, dtype=torch.bool)
    passable[1, 0, 0] = False
    return GridMDP(passable)


def lattice_mdp():
    return TabularMDP(torch.tensor([[1, 2], [2, 2], [2, 2]]), terminal=torch.tensor([False, False, True]))


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("kind", ["grid", "grid_state_action", "lattice"])
def test_planner_refuses_a_non_finite_reward(kind, value):
    if kind == "lattice":
        mdp = lattice_mdp()
        reward = torch.zeros(1, 3)
        reward[0, 1] = value
        where = "map 0, state (1,)"
    else:
        mdp = grid_mdp()
        reward = torch.zeros(2, *mdp.state_shape) if kind == "grid" else torch.zeros(2, 9, *mdp.state_shape)
        if kind == "grid":
            reward[1, 2, 3] = value
            where = "map 1, state (2, 3)"
        else:
            reward[1, 1, 2, 3] = value  # action 1 (a move) is available at (2, 3)
            where = "map 1, action 1, state (2, 3)"
    with pytest.raises(RewardError, match="must be finite") as e:
        soft_value_iteration(mdp, reward, horizon=5)
    assert where in str(e.value) and str(value) in str(e.value)


def test_planner_ignores_what_it_never_reads():
    """The masking rule: NaN on an impassable cell is zeroed, not planned with (and not refused)."""
    mdp = grid_mdp()
    reward = -torch.ones(2, *mdp.state_shape)
    reward[1, 0, 0] = float("nan")  # impassable on map 1
    plan = soft_value_iteration(mdp, reward, horizon=6)
    assert torch.isfinite(plan.values).all()


def test_planner_refuses_a_map_without_any_passable_cell():
    mdp = GridMDP(torch.zeros(1, 3, 3, dtype=torch.bool))
    with pytest.raises(RewardError, match="map 0 of the batch has no passable cell"):
        soft_value_iteration(mdp, torch.zeros(1, 3, 3), horizon=4)


def test_saving_non_finite_weights_is_refused_and_keeps_the_old_file(tmp_path):
    model = CellMLP(3, hidden=4, depth=1)
    path = tmp_path / "last.safetensors"
    save_checkpoint(path, model, step=1)
    before = file_hashes(tmp_path)
    with torch.no_grad():
        next(model.parameters())[0, 0] = float("nan")
    with pytest.raises(CheckpointError, match="hold NaN/inf") as e:
        save_checkpoint(path, model, step=2)
    assert str(path) in str(e.value)
    assert file_hashes(tmp_path) == before  # the last good checkpoint, and no temporary left


def test_loading_non_finite_weights_is_refused(tmp_path):
    from safetensors.torch import save_file

    model = CellMLP(3, hidden=4, depth=1)
    path = tmp_path / "good.safetensors"
    save_checkpoint(path, model, step=1)
    tensors = load_file(str(path))
    name = next(k for k in tensors if k.startswith("model.") and tensors[k].is_floating_point())
    tensors[name][...] = float("inf")
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    save_file(tensors, str(tmp_path / "nan.safetensors"), metadata=meta)  # written by something else
    fresh = CellMLP(3, hidden=4, depth=1)
    before = {k: v.clone() for k, v in fresh.state_dict().items()}
    with pytest.raises(CheckpointError, match="hold NaN/inf") as e:
        load_checkpoint(tmp_path / "nan.safetensors", fresh)
    assert "nan.safetensors" in str(e.value) and name[len("model.") :] in str(e.value)
    assert all(torch.equal(before[k], v) for k, v in fresh.state_dict().items())  # left untouched


def test_export_refuses_non_finite_weights(tmp_path):
    from deep_irl.export.onnx_model import ExportError, export_model

    ds = tiny_grid()
    model = CellMLP(3, hidden=4, depth=1)
    with torch.no_grad():
        next(model.parameters())[0, 0] = float("nan")
    with pytest.raises(ExportError, match="hold NaN/inf") as e:
        export_model(model, ds, tmp_path / "export")
    assert str(tmp_path / "export") in str(e.value)
    assert not (tmp_path / "export" / "reward.onnx").exists()


def test_torch_predict_raises_on_non_finite_output():
    model = CellMLP(3, hidden=4, depth=1)
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(float("nan"))
    with pytest.raises(ValueError, match="NaN/inf rewards for finite features"):
        model.predict(np.zeros((1, 3, 4, 4), np.float32))


def test_fit_stops_at_the_first_non_finite_step_without_updating():
    """A model whose reward turns NaN at step 3: TrainingDiverged names step 3 and the learning
    rate; weights stay those of step 2, and no checkpoint is written at step 3."""
    ds = tiny_grid()
    problem = Problem(ds, PlannerSpec(reach_goal=True, horizon_factor=1.5))

    class Breaks(CellMLP):
        calls = 0

        def forward(self, x):
            Breaks.calls += 1
            out = super().forward(x)
            return out * float("nan") if Breaks.calls >= 3 else out

    model = Breaks(3, hidden=4, depth=1, output="negative")
    opt = torch.optim.Adam(model.parameters(), lr=0.01)
    saved = []
    with pytest.raises(TrainingDiverged) as e:
        fit_maxent(
            model,
            opt,
            problem,
            FitSettings(steps=5, batch_maps=2, checkpoint_every=1, log_every=0),
            np.random.default_rng(0),
            checkpoint=lambda step, hist: saved.append(step),
        )
    assert e.value.step == 3 and "step 3" in str(e.value) and "learning rate 0.01" in str(e.value)
    assert saved == [1, 2]
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_a_diverging_run_exits_non_zero_and_keeps_finite_checkpoints(run_copy):
    """The acceptance case: resume a finished run with optim.lr=1e12 (applied, not ignored): the
    run diverges, exits 3, and last/best are the finite files they were."""
    before = file_hashes(run_copy / "checkpoints")
    out = subprocess.run(
        train_command(
            *TINY_RUN,
            f"hydra.run.dir={run_copy}",
            "trainer.resume=true",
            "trainer.steps=12",
            "optim.lr=1e12",
        ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 3, out.stdout[-2000:] + out.stderr[-2000:]
    assert "optim.lr 0.01 -> 1e+12" in out.stdout  # the new learning rate was applied
    assert "training diverged at step" in out.stdout and "learning rate 1e+12" in out.stdout
    assert "Kept:" in out.stdout and "best.safetensors" in out.stdout
    assert file_hashes(run_copy / "checkpoints") == before
    for name in ("last.safetensors", "best.safetensors"):
        tensors = load_file(str(run_copy / "checkpoints" / name))
        assert all(torch.isfinite(v).all() for k, v in tensors.items() if v.is_floating_point()), name
    assert not (run_copy / "run.lock").exists()
