"""Issue 27, the last unhelpful errors: every fault of the fault suite named, every diverging run
stopped. One test per row of the issue's table (in its order), then its "also" items."""

import json
import math
import resource
import shutil
import subprocess
import sys

import numpy as np
import onnx
import pytest
import torch
from safetensors.torch import load_file

from deep_irl.app.commands import EXIT_BAD_INPUT, EXIT_DIVERGED, USER_ERRORS
from deep_irl.app.config import TRAIN_RULES, ConfigError, check_config
from deep_irl.data import Problem
from deep_irl.export.loader import ModelFileError, load_reward_model
from deep_irl.files import DiskFullError, atomic_write
from deep_irl.io.ros_map import RosMapError, load_ros_map
from deep_irl.mdp import GridMDP
from deep_irl.planning import (
    PlannerSpec,
    demo_log_likelihood,
    expected_visitation,
    maxent_loss,
    soft_value_iteration,
)
from deep_irl.planning.checks import UnreachableGoalError
from deep_irl.planning.starts import Starts
from deep_irl.planning.trajectories import Trajectories
from deep_irl.rewards import CellMLP
from deep_irl.testing.faults import TINY_RUN, file_hashes, tiny_grid, train_command
from deep_irl.training.loop import FitSettings, TrainingDiverged, fit_maxent


def command(module: str, *overrides: str) -> list[str]:
    return [sys.executable, "-m", f"deep_irl.app.{module}", *overrides]


def run_cli(cmd, cwd, **kw):
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=cwd, **kw)
    return out.returncode, out.stdout + out.stderr


def one_line_error(text: str) -> str:
    """The command's error line; the output holds no traceback."""
    assert "Traceback" not in text, text[-3000:]
    errors = [line for line in text.splitlines() if "[ERROR]" in line or line.startswith("/")]
    assert errors, text[-3000:]
    return errors[-1]


# ---------------------------------------------------------------------- row 1
def walled_in():
    """Two 4 x 5 maps with a goal at (0, 4); on map 1 a wall (column 1) shuts the start (0, 0) in."""
    passable = torch.ones(2, 4, 5, dtype=torch.bool)
    passable[1, :, 1] = False
    goals = torch.zeros(2, 4, 5, dtype=torch.bool)
    goals[:, 0, 4] = True
    start = torch.zeros(2, 4, 5)
    start[:, 0, 0] = 1
    return GridMDP(passable, goals=goals), -torch.ones(2, 4, 5), start


def test_row1_a_start_walled_off_from_its_goal_is_named_under_reach_goal():
    mdp, reward, start = walled_in()
    with pytest.raises(UnreachableGoalError, match=r"the goal is unreachable from map 1's start \(0, 0\)"):
        maxent_loss(mdp, reward, torch.zeros(2, 4, 5), start, horizon=10, reach_goal=True)
    demos = Trajectories(
        torch.tensor([0, 1]),
        torch.tensor([[0, 1, 2, 3, 4], [0, 5, 10, 15, -1]]),  # map 0: to its goal; map 1: down the wall
        torch.tensor([5, 4]),
        horizons=torch.tensor([10, 10]),
    )
    with pytest.raises(
        UnreachableGoalError, match=r"unreachable from map 1's start \(0, 0\) \(demonstration 1"
    ):
        demo_log_likelihood(mdp, reward, demos, horizon=10, reach_goal=True)
    assert UnreachableGoalError in USER_ERRORS  # a command says it in one line (exit 2)
    # The reachable map alone plans as before: a finite loss.
    one = GridMDP(mdp.state_mask[:1], goals=mdp.terminal[:1])
    assert math.isfinite(
        float(maxent_loss(one, reward[:1], torch.zeros(1, 4, 5), start[:1], horizon=10, reach_goal=True))
    )


# ---------------------------------------------------------------------- rows 2 and 3
def no_starts():
    empty = torch.zeros(0, dtype=torch.long)
    return Starts(empty, empty, torch.zeros(0), empty)


def test_row2_a_batch_of_no_maps_plans_to_an_empty_result_finite_horizon():
    mdp = GridMDP(torch.ones(0, 4, 5, dtype=torch.bool))
    for method in ("auto", "log"):
        plan = soft_value_iteration(mdp, torch.zeros(0, 4, 5), horizon=5, method=method)
        assert plan.values.shape == (6, 0, 4, 5) and plan.policy(0).shape == (0, 9, 4, 5)
        assert expected_visitation(plan, torch.zeros(0, 4, 5)).shape == (0, 4, 5)
        assert expected_visitation(plan, no_starts()).shape == (0, 4, 5)


def test_row3_a_batch_of_no_maps_plans_to_an_empty_result_discounted():
    mdp = GridMDP(torch.ones(0, 4, 5, dtype=torch.bool))
    plan = soft_value_iteration(mdp, torch.zeros(0, 4, 5), gamma=0.9)
    assert plan.values.shape == (0, 4, 5) and plan.policy().shape == (0, 9, 4, 5)
    assert expected_visitation(plan, torch.zeros(0, 4, 5)).shape == (0, 4, 5)
    assert expected_visitation(plan, no_starts()).shape == (0, 4, 5)


# ---------------------------------------------------------------------- rows 4 and 5
@pytest.mark.parametrize("edit", ["channels", "channels and names"])
def test_row4_a_card_that_disagrees_with_its_graph_is_a_damaged_export(exported, tmp_path, edit):
    model = onnx.load(str(exported / "reward.onnx"))
    prop = next(p for p in model.metadata_props if p.key == "deep_irl.model_card")
    card = json.loads(prop.value)
    card["input"]["channels"] = 2  # the graph takes 3
    if edit == "channels and names":
        card["input"]["feature_names"] = ["road", "grass"]
    prop.value = json.dumps(card)
    onnx.save(model, str(tmp_path / "reward.onnx"))
    with pytest.raises(ModelFileError, match="the model card and the model disagree: damaged export") as e:
        load_reward_model(tmp_path)
    assert str(tmp_path / "reward.onnx") in str(e.value) and "the ONNX graph takes 3" in str(e.value)
    assert ModelFileError in USER_ERRORS
    load_reward_model(exported)  # the undamaged export loads


def test_row5_nan_in_a_features_npy_names_the_file_the_channel_and_the_cell(exported, tmp_path):
    features = np.random.default_rng(0).random((3, 5, 6)).astype(np.float32)
    features[2, 3, 4] = np.nan
    np.save(tmp_path / "f.npy", features)
    code, text = run_cli(
        command("costmap", f"export={exported}", "features=f.npy", "feature_names=[road,grass,dist]"),
        tmp_path,
    )
    line = one_line_error(text)
    assert code == EXIT_BAD_INPUT, text[-2000:]
    assert (
        f"{tmp_path / 'f.npy'}: features must be finite: channel 2 ('dist') holds nan at cell (row 3, col 4)"
        in line
    )
    assert "reward.onnx" not in line


# ---------------------------------------------------------------------- row 6
def test_row6_eval_on_data_with_other_channels_names_both_channel_lists(run_copy):
    before = file_hashes(run_copy)
    code, text = run_cli(
        command("evaluate", f"ckpt={run_copy}", "data_path=pkg://datasets/objectworld.npz"), run_copy.parent
    )
    line = one_line_error(text)
    assert code == EXIT_BAD_INPUT, text[-2000:]
    trained = "['road', 'path', 'grass', 'water', 'dist_building', 'dist_water']"
    assert f"trained on the feature channels {trained}, but the data has ['dist_inner_0'" in line, line
    assert "reach_goal" not in line
    assert file_hashes(run_copy) == before


# ---------------------------------------------------------------------- row 7
@pytest.fixture(scope="module")
def run_on_a_copy(tmp_path_factory):
    """A finished tiny run trained on a private copy of navigation.npz (that the test may move)."""
    from deep_irl.app.common import DATA_DIR
    from deep_irl.app.train import compose_config, run

    root = tmp_path_factory.mktemp("moved")
    shutil.copy(DATA_DIR / "navigation.npz", root / "nav.npz")
    run(compose_config([*TINY_RUN, f"data.path={root / 'nav.npz'}"]), root / "run")
    return root


def test_row7_export_after_the_dataset_moved_says_why_and_takes_its_new_path(run_on_a_copy):
    from deep_irl.app.export import export_run

    root = run_on_a_copy
    (root / "nav.npz").rename(root / "nav_moved.npz")
    with pytest.raises(ConfigError) as e:
        export_run(root / "run")
    msg = str(e.value)
    assert f"{root / 'nav.npz'}: the run's training dataset is not there" in msg
    assert "model card" in msg and "data_path=<file>" in msg
    assert not (root / "run" / "export").exists()
    code, text = run_cli(command("export", "ckpt=run", "data_path=nav_moved.npz"), root)
    assert code == 0, text[-3000:]
    card = json.loads((root / "run" / "export" / "model_card.json").read_text())
    assert card["training"]["data"] == str(root / "nav.npz")  # as trained
    assert card["training"]["data_read_from"] == str(root / "nav_moved.npz")
    assert load_reward_model(root / "run" / "export").feature_names == card["input"]["feature_names"]


# ---------------------------------------------------------------------- row 8
def small_file_limit():
    resource.setrlimit(resource.RLIMIT_FSIZE, (20 * 1024, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))


def test_row8_disk_full_at_the_first_checkpoint_names_the_file(tmp_path):
    run_dir = tmp_path / "run"
    code, text = run_cli(
        train_command(*TINY_RUN, f"hydra.run.dir={run_dir}"), tmp_path, preexec_fn=small_file_limit
    )
    line = one_line_error(text)
    assert code == EXIT_BAD_INPUT, text[-2000:]
    assert f"cannot write {run_dir / 'checkpoints' / 'best.safetensors'}: disk full (File too large" in line
    assert "SafetensorError" not in text
    assert not list((run_dir / "checkpoints").iterdir())  # no half-written file, no temporary
    assert not (run_dir / "run.lock").exists()


def test_row8_every_atomic_write_names_a_full_disk_and_keeps_the_old_file(tmp_path):
    import errno

    path = tmp_path / "metrics.json"
    path.write_text("old")
    with pytest.raises(DiskFullError, match=f"cannot write {path}: disk full") as e:
        with atomic_write(path) as tmp:
            raise OSError(errno.ENOSPC, "No space left on device", tmp)
    assert e.value.errno == errno.ENOSPC and DiskFullError in USER_ERRORS
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


# ---------------------------------------------------------------------- row 9
@pytest.mark.parametrize("text", ["P5 this is text\n", "P2\n2 2\n255\n1 2 x 4\n", "just a text file\n"])
def test_row9_a_text_file_named_pgm_is_a_named_map_error(tmp_path, text):
    (tmp_path / "m.pgm").write_text(text)
    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    with pytest.raises(RosMapError) as e:
        load_ros_map(tmp_path / "m.yaml")
    msg = str(e.value)
    assert msg.startswith(
        f"{tmp_path / 'm.pgm'}: cannot read the map image (named by {tmp_path / 'm.yaml'})"
    ), msg
    assert "Save it as an 8-bit PGM or PNG" in msg


# ---------------------------------------------------------------------- row 10
def test_row10_a_run_whose_loss_climbs_without_nan_exits_diverged(tmp_path):
    """The issue's run: a linear model at lr 1e6 (val/nll 47 untrained, then 7e6, 1.5e7)."""
    run_dir = tmp_path / "run"
    code, text = run_cli(
        train_command(*TINY_RUN, "model=linear", "optim.lr=1e6", f"hydra.run.dir={run_dir}"), tmp_path
    )
    line = one_line_error(text)
    assert code == EXIT_DIVERGED, text[-3000:]
    assert "step 0: val/nll" in text and "(the untrained model)" in text  # 47.07 here
    assert "training diverged at step 4: val/nll" in line and "the untrained model's validation NLL" in line
    assert "at 2 validations in a row (steps 2, 4" in line
    assert "trainer.resume=true" not in line  # last.safetensors (step 2) is past the divergence
    assert "overwrite=true optim.lr=<smaller>" in line
    assert not (run_dir / "metrics.json").exists()  # not reported as a finished run
    assert not (run_dir / "checkpoints" / "best.safetensors").exists()  # no validation was a best


def test_row10_a_resumed_run_that_diverges_keeps_its_best_model(run_copy):
    best = run_copy / "checkpoints" / "best.safetensors"
    before = file_hashes(run_copy / "checkpoints")
    code, text = run_cli(
        train_command(
            *TINY_RUN, f"hydra.run.dir={run_copy}", "trainer.resume=true", "trainer.steps=12", "optim.lr=10"
        ),
        run_copy.parent,
    )
    line = one_line_error(text)
    assert code == EXIT_DIVERGED, text[-3000:]
    assert "training diverged at step" in line and "the best validation NLL (step 4)" in line
    assert (
        f"The best model: ckpt={best}" in line
        or "The best model: ckpt=run/checkpoints/best.safetensors" in line
    )
    assert file_hashes(run_copy / "checkpoints")[best.name] == before[best.name]  # kept as it was
    tensors = load_file(str(best))
    assert all(torch.isfinite(v).all() for v in tensors.values() if v.is_floating_point())
    code, text = run_cli(command("evaluate", f"ckpt={best}", "split=val"), run_copy.parent)
    assert code == 0, text[-2000:]  # the hint works


def test_row10_the_rule_counts_validations_above_and_never_makes_them_best():
    problem = Problem(tiny_grid(), PlannerSpec(reach_goal=True, horizon_factor=1.5))
    nlls = iter([10.0, 9.0, 25.0, 8.0, 19.0, float("nan"), 30.0])  # steps 1..7
    bests, saved = [], []

    def run(settings, untrained=math.inf):
        model = CellMLP(3, hidden=4, depth=1, output="negative")
        return fit_maxent(
            model,
            torch.optim.Adam(model.parameters(), lr=0.01),
            problem,
            settings,
            np.random.default_rng(0),
            validate=lambda net, step, final: {"nll": next(nlls)},
            on_best=lambda step, nll: bests.append(step),
            checkpoint=lambda step, hist: saved.append(step),
            untrained_nll=untrained,
        )

    settings = FitSettings(steps=9, batch_maps=2, eval_every=1, log_every=0, checkpoint_every=1)
    with pytest.raises(TrainingDiverged) as e:
        run(settings)
    # 10, 9: best; 25 > 2 x 9: above (1 of 2); 8: best (the count restarts); 19 > 2 x 8 and NaN:
    # the second above in a row stops the run at step 6, before its checkpoint
    assert e.value.step == 6 and e.value.diverged_from == 5 and "steps 5, 6" in str(e.value)
    assert bests == [1, 2, 4] and saved == [1, 2, 3, 4, 5]  # no checkpoint of step 6
    nlls = iter([100.0, 150.0])  # both above 2 x the untrained model's 40
    bests.clear()
    with pytest.raises(TrainingDiverged, match="the untrained model's validation NLL"):
        run(FitSettings(steps=4, batch_maps=2, eval_every=1, log_every=0), untrained=40.0)
    assert bests == []
    nlls = iter([10.0, 25.0, 30.0, 40.0])
    assert run(FitSettings(steps=4, batch_maps=2, eval_every=1, log_every=0, diverge_patience=0)) == 4  # off


# ---------------------------------------------------------------------- the "also" items
@pytest.mark.parametrize(
    "overrides,message",
    [
        (
            ("planner.horizon=null", "planner.gamma=1.0"),
            "planner.gamma=1.0 is not allowed: expected a number in [0, 1)",
        ),
        (("trainer.device=cuda",), "trainer.device=cuda but no CUDA device is available"),
    ],
)
@pytest.mark.parametrize("where", ["hydra.run.dir", "default run dir"])
def test_config_errors_are_one_line_without_a_traceback(tmp_path, overrides, message, where):
    if "cuda" in message and torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    args = [*TINY_RUN, *overrides] + (
        [f"hydra.run.dir={tmp_path / 'run'}"] if where == "hydra.run.dir" else []
    )
    code, text = run_cli(train_command(*args), tmp_path)
    assert code == EXIT_BAD_INPUT and message in one_line_error(text), text[-2000:]
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_list_values_show_inline_in_config_errors():
    from deep_irl.app.train import compose_config

    with pytest.raises(ConfigError) as e:
        check_config(compose_config(["data.split=[1.0]"]), TRAIN_RULES)
    assert "data.split=[1.0] is not allowed" in str(e.value) and "\n" not in str(e.value)


def test_the_run_directory_suggests_resume_only_where_it_would_work(run_copy, tmp_path):
    from deep_irl.app import rundir
    from deep_irl.app.train import compose_config

    def refusal(*overrides):
        cfg = compose_config([*TINY_RUN, *overrides])
        with pytest.raises(rundir.RunDirError) as e:
            rundir.prepare(run_copy, _resolved(cfg), "false", False, main=False)
        return str(e.value)

    same = refusal()
    assert "Continue it with trainer.resume=true" in same
    rundir.prepare(run_copy, _resolved(compose_config(TINY_RUN)), "true", False, main=False)  # and it would
    other = refusal("model=linear")
    assert (
        "trainer.resume=true" not in other
        and "It cannot be resumed with this config (model._target_" in other
    )
    (run_copy / "checkpoints" / "last.safetensors").unlink()  # best.safetensors alone
    alone = refusal()
    assert "trainer.resume=true" not in alone and "no last.safetensors to resume from" in alone


def _resolved(cfg):
    from omegaconf import OmegaConf, open_dict

    from deep_irl.app.common import canonical_path

    with open_dict(cfg):
        cfg.data.path = canonical_path(cfg.data.path)
    return OmegaConf.to_container(cfg, resolve=True)
