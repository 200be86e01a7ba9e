"""Installed, not just checked out: build the wheel, install it (no -e) into a fresh virtual
environment, and run the commands from a folder outside the checkout with relative paths,
including a config folder of the user's own (--config-dir). Slow (about 2 minutes: the install
copies torch); CI runs it."""

import json
import textwrap
import zipfile

import pytest

from deep_irl.testing.shell import sh


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")  # one worker builds the wheel, once
def test_wheel_in_a_fresh_venv_runs_every_command_from_the_users_folder(installed, tmp_path):
    names = zipfile.ZipFile(installed.wheel).namelist()
    assert "deep_irl/conf/train.yaml" in names and "deep_irl/datasets/navigation.npz" in names
    assert "deep_irl/datasets/highway_drivers_summary.json" in names  # the driver data's collection record
    assert "deep_irl/conf/hydra/launcher/slurm.yaml" in names
    assert "deep_irl/conf/hydra/help/command.yaml" in names and "deep_irl/conf/dataset.yaml" in names
    venv, bin_ = installed.venv, installed.bin

    user = tmp_path / "my project"  # a folder of the user's, with a space in its name
    (user / "conf" / "experiment").mkdir(parents=True)
    (user / "conf" / "experiment" / "mine.yaml").write_text(
        textwrap.dedent(
            """\
            # @package _global_
            # A user's own experiment: the shipped navigation preset with a smaller model.
            defaults:
              - navigation
            experiment_name: mine
            model:
              hidden: 8
            """
        )
    )
    out = sh([bin_ / "python", "-m", "deep_irl", "--help"], cwd=user)
    for name in ("data", "train", "eval", "export", "costmap", "plan", "primitives", "collect", "worlds"):
        assert f"deep-irl-{name}" in out and (bin_ / f"deep-irl-{name}").exists()

    fast = ["debug=fast", "trainer.threads=1"]
    out = sh([bin_ / "deep-irl-train", *fast, "hydra.run.dir=runs/first"], cwd=user)
    assert "held-out metrics:" in out and "run directory:  runs/first" in out
    run = user / "runs" / "first"
    assert (run / "checkpoints" / "last.safetensors").exists() and (run / "metrics.json").exists()

    # the user's config folder joins the search path the Hydra way
    out = sh(
        [
            bin_ / "deep-irl-train",
            "--config-dir",
            "conf",
            "experiment=mine",
            *fast,
            "hydra.run.dir=runs/mine",
        ],
        cwd=user,
    )
    cfg = (user / "runs" / "mine" / "config.yaml").read_text()
    assert "experiment_name: mine" in cfg and "hidden: 8" in cfg

    out = sh([bin_ / "deep-irl-eval", "ckpt=runs/first", "split=val"], cwd=user)
    assert (run / "eval_val.json").exists()
    out = sh([bin_ / "deep-irl-export", "ckpt=runs/first"], cwd=user)
    assert "runs/first/export/reward.onnx" in out
    card = json.loads((run / "export" / "model_card.json").read_text())
    assert card["provenance"]["reproduce"] == "deep-irl-train debug=fast trainer.threads=1"
    out = sh(
        [
            bin_ / "deep-irl-costmap",
            "export=runs/first/export",
            "features=pkg://datasets/navigation.npz",
            "map_index=1",
        ],
        cwd=user,
    )
    assert "runs/first/costmaps/navigation_map1.yaml" in out
    assert (run / "costmaps" / "navigation_map1.pgm").exists()
    out = sh([bin_ / "deep-irl-primitives", "out=runs/car16.json"], cwd=user)
    assert "to runs/car16.json" in out and (user / "runs" / "car16.json").exists()

    # everything landed in the user's folder, nothing in the installed package
    assert sorted(p.name for p in user.iterdir()) == ["conf", "runs"]
    site = next((venv / "lib").glob("python*/site-packages/deep_irl"))
    assert not list(site.rglob("*.safetensors")) and not (site / "outputs").exists()
