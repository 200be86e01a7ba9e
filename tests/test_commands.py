"""Every command a user is told to run is installed and listed; each refuses, by name, a setting it
does not know (with the settings its group has); each --help shows its own settings; driving
takes highway-env's lane and vehicle counts and keeps pygame off the console."""

import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from omegaconf import OmegaConf

from deep_irl.__main__ import COMMANDS, usage
from deep_irl.app.config import ConfigError
from deep_irl.app.overrides import check_overrides, split_command_line

REPO = Path(__file__).resolve().parents[1]
CONFIG = {"data": "dataset"}  # command -> its config file, where the names differ


def _config(name: str) -> str:
    return CONFIG.get(name, name)


def test_every_installed_command_is_listed_with_one_line_each():
    section = (REPO / "pyproject.toml").read_text().split("[project.scripts]")[1].split("\n[")[0]
    scripts = dict(re.findall(r'^(deep-irl-\w+) = "([\w.:]+)"', section, re.M))
    assert sorted(scripts) == sorted(f"deep-irl-{n}" for n in COMMANDS)
    for name, (module, _) in COMMANDS.items():
        assert scripts[f"deep-irl-{name}"] == f"{module}:main"
        assert (REPO / "conf" / f"{_config(name)}.yaml").is_file()
    lines = [ln for ln in usage().splitlines() if ln.startswith("  ")]
    assert len(lines) == len(COMMANDS) and all(
        f"deep-irl-{n}" in ln for n, ln in zip(COMMANDS, lines, strict=True)
    )


@pytest.mark.parametrize(
    "name,override,group",
    [
        ("train", "+trainer.stepz=3", "trainer has: algorithm,"),
        ("train", "model.hiden=3", "model has: _target_,"),
        ("eval", "+driving.lane_count=4", "driving has: episodes,"),
        ("export", "++opsett=17", "its top-level settings are: ckpt,"),
        ("costmap", "+distance_clipp=1", "its top-level settings are: export,"),
        ("primitives", "+foo=1", "its top-level settings are: out,"),
        ("data", "+topics=/odom", "its top-level settings are: map,"),
        ("plan", "startt=[1,2]", "its top-level settings are: costmap,"),
        ("collect", "+target_speed=[10]", "its top-level settings are: style,"),
        ("worlds", "navigation.terrain=3", "navigation has: terrains,"),
    ],
)
def test_every_command_refuses_a_setting_it_does_not_know(name, override, group):
    key = override.lstrip("+").split("=")[0]
    with pytest.raises(ConfigError, match=r"deep-irl-" + name) as e:
        check_overrides(f"deep-irl-{name}", _config(name), [override])
    msg = str(e.value)
    assert f"{key} (in '{override}') is not a setting of deep-irl-{name}" in msg and group in msg


def test_what_a_command_may_add_or_choose_is_kept(tmp_path):
    ok = [
        ("costmap", ["export=e", "features=m.yaml", "+extra_layers.grass=g.png"]),  # an open mapping
        ("train", ["experiment=car_lattice", "model.cell=linear", "++trainer.steps=3", "seed=0,1"]),
        ("train", ["model=conv", "hydra.run.dir=runs/a", "hydra/launcher=basic", "+hydra.job.env_set.X=1"]),
        ("eval", ["ckpt=r", "driving.lanes_count=4", "driving.vehicles_count=30"]),
        ("data", ["map=m.yaml", "recordings=[a.csv]", "out=d.npz", "+extra_layers.grass=g.png"]),
    ]
    for name, overrides in ok:
        check_overrides(f"deep-irl-{name}", _config(name), overrides)
    # a user's own experiment (--config-dir) with keys of its own
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "mine.yaml").write_text(
        "# @package _global_\ndefaults:\n  - navigation\nmine:\n  level: 1\n"
    )
    check_overrides("deep-irl-train", "train", ["experiment=mine", "mine.level=2"], tmp_path)
    with pytest.raises(ConfigError, match="mine.levl"):
        check_overrides("deep-irl-train", "train", ["experiment=mine", "mine.levl=2"], tmp_path)
    assert split_command_line(["--config-dir", "conf", "-m", "a=1", "--cfg", "job", "+b=2"]) == (
        ["a=1", "+b=2"],
        "conf",
    )


def test_an_unknown_setting_exits_2_naming_it(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "deep_irl", "eval", "ckpt=RUN", "driving.episodes=1", "+driving.lane_count=4"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    assert "driving.lane_count (in '+driving.lane_count=4') is not a setting of deep-irl-eval" in res.stdout
    assert "Did you mean driving.lanes_count?" in res.stdout
    assert list(tmp_path.iterdir()) == []


def test_help_shows_the_commands_own_settings_only(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "deep_irl", "primitives", "--help"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("deep-irl-primitives: write a car's motion primitives")
    assert "turning_radius: 1.0" in res.stdout and "== Settings ==" in res.stdout
    assert "experiment" not in res.stdout and "hparams_search" not in res.stdout
    for name in COMMANDS:
        if name != "train":
            cfg = OmegaConf.load(REPO / "conf" / f"{_config(name)}.yaml")
            assert {"override hydra/help": "command"} in list(cfg.defaults), name
            assert cfg.hydra.help.app_name == f"deep-irl-{name}", name


def test_driving_takes_highway_envs_lane_and_vehicle_counts():
    from deep_irl.app.evaluate import driving_settings

    d = OmegaConf.create(
        {"env_id": None, "density": None, "simulation_frequency": None, "lanes_count": 4, "vehicles_count": 35,
         "max_steps": None, "style": None}
    )  # fmt: skip
    settings, _ = driving_settings(d, SimpleNamespace(meta={}, feature_names=["x"]))
    assert settings.config["lanes_count"] == 4 and settings.config["vehicles_count"] == 35
    from deep_irl.envs.highway import make_env

    env = make_env(settings)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert len(u.road.network.all_side_lanes(u.vehicle.lane_index)) == 4
        assert len(u.road.vehicles) == 36  # the ego and 35 others
    finally:
        env.close()


def test_driving_keeps_pygame_quiet_without_touching_the_video_driver(monkeypatch):
    from deep_irl.envs.highway import quiet_pygame

    for k in ("SDL_AUDIODRIVER", "XDG_RUNTIME_DIR", "PYGAME_HIDE_SUPPORT_PROMPT", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(k, raising=False)
    quiet_pygame()
    import os

    assert os.environ["SDL_AUDIODRIVER"] == "dummy" and os.path.isdir(os.environ["XDG_RUNTIME_DIR"])
    assert "SDL_VIDEODRIVER" not in os.environ
    res = subprocess.run(
        [sys.executable, "-c", "from deep_irl.envs.highway import make_env; e = make_env(render_mode='rgb_array'); "
         "e.reset(seed=0); f = e.render(); print(f.mean() > 10); e.close()"],
        capture_output=True, text=True, env={k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"},
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "True" and res.stderr.strip() == ""  # frames drawn, nothing said


def test_worlds_and_collect_write_validated_datasets(tmp_path, monkeypatch, capsys):
    from deep_irl.app.collect import run_collect
    from deep_irl.app.train import compose_config
    from deep_irl.app.worlds import run_worlds
    from deep_irl.data import load_dataset

    monkeypatch.chdir(tmp_path)
    run_worlds(
        compose_config(
            ["only=[navigation]", "navigation.terrains=2", "navigation.size=16", "out=w"], name="worlds"
        )
    )
    assert load_dataset(tmp_path / "w" / "navigation.npz").n_maps == 8
    (summary,) = run_collect(
        compose_config(["style=idm", "densities=[0.6]", "episodes=1", "seed=3", "out=d"], name="collect")
    )
    ds = load_dataset(tmp_path / "d" / "highway_idm.npz")
    assert ds.meta["target_speeds"] == [10.0, 15.0, 20.0, 25.0, 30.0] and ds.meta["collisions"] == "absorbing"
    assert summary["decisions"] == len(ds) > 0 and (tmp_path / "d" / "highway_drivers_summary.json").exists()
    assert "idm: " in capsys.readouterr().out
    with pytest.raises(
        ConfigError, match="deep-irl-collect: style='bus' is not allowed: expected one of idm"
    ):
        run_collect(compose_config(["style=bus", "out=d"], name="collect"))
