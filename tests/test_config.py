"""Configs are checked when composed: a bad value fails at once, before any data is loaded, with a
message naming the key, the value and what is allowed; a data group without its experiment says
which experiment to use; the defaults list says what runs."""

import subprocess
import sys
import time

import pytest

from deep_irl.app.config import ConfigError
from deep_irl.app.train import compose_config, run

# Each bad value with the key the message must name. data.path points nowhere: if the check ran
# after loading data, the error would be a missing file instead of the ConfigError.
BAD = [
    ("trainer.steps=abc", "trainer.steps"),
    ("trainer.steps=-5", "trainer.steps"),
    ("trainer.steps=2.5", "trainer.steps"),
    ("optim.lr=fast", "optim.lr"),
    ("optim.lr=0", "optim.lr"),
    ("trainer.device=gpu", "trainer.device"),
    ("trainer.batch_maps=0", "trainer.batch_maps"),
    ("data.split=[1.0]", "data.split"),
    ("data.split=[0.5,0.2,0.2]", "data.split"),
    ("planner.horizon=abc", "planner.horizon"),
    ("planner.horizon=0", "planner.horizon"),
    ("planner.gamma=1.5", "planner.gamma"),
    ("planner.method=fast", "planner.method"),
    ("trainer.objective=mse", "trainer.objective"),
    ("model.hidden=-1", "model.hidden"),
    ("trainer.resume=maybe", "trainer.resume"),
]


@pytest.mark.parametrize("override,key", BAD)
def test_bad_value_fails_before_data_load_naming_the_key(tmp_path, override, key):
    cfg = compose_config([override, "data.path=does/not/exist.npz"])
    with pytest.raises(ConfigError) as err:
        run(cfg, tmp_path / "run")
    msg = str(err.value)
    assert f"{key}=" in msg and "expected" in msg, msg
    assert not (tmp_path / "run").exists()  # nothing written either


def test_good_values_pass_the_check(tmp_path):
    from deep_irl.app.config import TRAIN_RULES, check_config

    for exp in ("navigation", "objectworld", "binaryworld", "highway_lattice"):
        check_config(compose_config([f"experiment={exp}"]), TRAIN_RULES)
    check_config(
        compose_config(["trainer.device=cuda:1", "planner.horizon=null", "planner.gamma=0.9"]), TRAIN_RULES
    )


def test_data_group_without_its_experiment_says_which_to_use():
    with pytest.raises(ConfigError, match=r"experiment=objectworld"):
        compose_config(["data=objectworld"])
    cfg = compose_config(["experiment=objectworld"])  # the way that works
    assert cfg.data.path.endswith("objectworld.npz") and cfg.trainer.objective == "likelihood"
    # an explicit experiment with another dataset is the user's choice
    cfg = compose_config(["experiment=navigation", "data=objectworld"])
    assert cfg.data.path.endswith("objectworld.npz")


def test_defaults_list_is_what_runs():
    """train.yaml's defaults name the model the default experiment trains (no hidden override)."""
    from pathlib import Path

    import yaml

    from deep_irl.app.common import CONF_DIR

    defaults = yaml.safe_load((Path(CONF_DIR) / "train.yaml").read_text())["defaults"]
    groups = {k: v for d in defaults if isinstance(d, dict) for k, v in d.items()}
    cfg = compose_config([])
    assert cfg.model._target_.endswith(
        groups["model"].replace("cell_mlp", "CellMLP").replace("conv", "ConvReward")
    )
    assert cfg.data.path == f"pkg://datasets/{groups['data']}.npz"
    assert cfg.experiment_name == groups["experiment"]


def test_the_command_exits_2_with_the_message_and_no_traceback(tmp_path):
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "deep_irl", "train", "trainer.steps=abc", "hydra.run.dir=run"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    out = res.stdout + res.stderr
    assert res.returncode == 2, out
    assert "trainer.steps='abc' is not allowed: expected an integer >= 1" in out
    assert "Traceback" not in out
    assert time.perf_counter() - t0 < 60


@pytest.mark.parametrize("world", ["objectworld", "binaryworld"])
def test_conv_presets_put_per_cell_layers_before_the_context(world):
    """The conv presets chosen on validation NLL (docs/results.md, "conv on BinaryWorld")."""
    m = compose_config([f"experiment={world}_conv"]).model
    assert m._target_.endswith("ConvReward") and (m.hidden, list(m.dilations)) == (16, [1])
    assert (m.pointwise, m.context_dropout) == (2, 0.5)


@pytest.mark.parametrize(
    "override,key",
    [("model.pointwise=-1", "model.pointwise"), ("model.context_dropout=1.0", "model.context_dropout")],
)
def test_conv_options_are_checked(tmp_path, override, key):
    cfg = compose_config(["model=conv", override, "data.path=does/not/exist.npz"])
    with pytest.raises(ConfigError, match=f"{key}="):
        run(cfg, tmp_path / "run")
