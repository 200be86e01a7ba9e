"""The car lattice end to end, small: the world's experts are optimal (against hard value iteration
on the same lattice), the dataset round-trips and rejects bad steps by name, the lattice reward
agrees with the numpy primitive costs, a short run trains, evaluates and exports with the lattice
card, the planning script draws from the export, grid paths are checked for drivability."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from deep_irl.data import DatasetError, PoseLatticeDataset, load_dataset
from deep_irl.data.worlds import make_car_lattice
from deep_irl.eval.pose_lattice import drivable
from deep_irl.mdp import generate_primitives
from deep_irl.planning import value_iteration
from deep_irl.planning.search import pose_path_cost, primitive_costs
from deep_irl.rewards import PoseLatticeReward


@pytest.fixture(scope="module")
def small():
    return make_car_lattice(
        n_terrains=2, size=16, goals_per_terrain=2, paths_per_goal=(1, 2), seed=3, min_separation_m=3.0
    )


def test_experts_are_least_cost_by_hard_value_iteration(small):
    ds = small
    mdp = ds.mdp()
    table = mdp.primitive_index()
    for j in range(len(ds)):
        m = int(ds.traj_map[j])
        edge = primitive_costs(ds.true_cell_cost[m], ds.primitives, ds.true_weights)
        R = torch.zeros(1, mdp.n_actions, *mdp.state_shape, dtype=torch.float64)
        for k in range(table.shape[0]):
            for a in range(table.shape[1]):
                R[0, a, k] = -torch.from_numpy(edge[table[k, a]])
        path = ds.paths[j]
        T = 3 * len(path)
        hard = value_iteration(mdp.select([m]), R, horizon=T, reach_goal=True)
        _, H, W = mdp.state_shape
        s = (path[:, 0] * H + path[:, 1]) * W + path[:, 2]
        best = -float(hard.values[0, 0].reshape(-1)[s[0]])
        assert abs(pose_path_cost(mdp, edge, s, path[:-1, 3]) - best) < 1e-6


def test_dataset_round_trips_and_rejects_bad_steps(small, tmp_path):
    small.save(tmp_path / "c.npz")
    back = load_dataset(tmp_path / "c.npz")
    assert isinstance(back, PoseLatticeDataset) and len(back) == len(small)
    assert all(np.array_equal(a, b) for a, b in zip(back.paths, small.paths, strict=True))
    assert back.primitives.sha256 == small.primitives.sha256

    def broken(edit, match):
        paths = [p.copy() for p in small.paths]
        edit(paths[0])
        with pytest.raises(DatasetError, match=match):
            PoseLatticeDataset(
                features=small.features,
                passable=small.passable,
                feature_names=small.feature_names,
                primitives=small.primitives,
                paths=paths,
                traj_map=small.traj_map,
                goal_cells=small.goal_cells,
                source="bad.npz",
            )

    def other_action(p):
        p[0, 3] = (p[0, 3] + 1) % small.primitives.max_per_heading

    broken(other_action, r"bad.npz: path 0 step 0: pose .* (leads to|is not an available)")
    broken(lambda p: p.__setitem__((0, 1), 99), "path 0 step 0: pose .* is off map")
    broken(lambda p: p.__setitem__((-1, 3), 0), "the last step's action is 0")


def test_lattice_reward_equals_the_numpy_primitive_costs(small):
    torch.manual_seed(1)
    model = PoseLatticeReward(
        len(small.feature_names), small.primitives, cell="cell_mlp", cell_kwargs={"hidden": 8}
    )
    for p in model.cell.parameters():
        torch.nn.init.normal_(p, std=0.3)
    with torch.no_grad():
        model.raw_weight.copy_(torch.tensor([0.02, 0.1, 0.05]))
    feats = torch.from_numpy(small.features[0]).unsqueeze(0).double()
    model = model.double()
    R = model(feats)[0].detach().numpy()
    cost = model.cell_cost(feats)[0].detach().numpy()
    edge = primitive_costs(cost, small.primitives, model.weights.detach().numpy())
    table = small.primitives.table
    m = small.primitives.margin
    for k in range(table.shape[0]):
        for a in range(table.shape[1]):
            if table[k, a] >= 0:  # away from the border, where swept cells may leave the map
                assert np.allclose(R[a, k, m:-m, m:-m], -edge[table[k, a], m:-m, m:-m], atol=1e-10)
    assert (model.weights > 0).all()


def test_drivability_of_grid_paths():
    prims = generate_primitives(8, 1.0, 0.5, turns=(1,))
    passable = np.ones((12, 12), dtype=bool)
    straight = np.array([[6, c] for c in range(1, 11)])
    assert drivable(passable, straight, prims, 0, (6, 10), tube=0)
    # a 90-degree corner inside a one-cell corridor: a grid path takes it, a car cannot
    corner = np.array([[6, c] for c in range(1, 7)] + [[r, 6] for r in range(5, 0, -1)])
    corridor = np.zeros_like(passable)
    corridor[corner[:, 0], corner[:, 1]] = True
    assert not drivable(corridor, corner, prims, 0, (1, 6), tube=1)
    assert drivable(passable, corner, prims, 0, (1, 6), tube=3)  # with room to swing out it can


@pytest.mark.slow
def test_short_run_evaluates_exports_and_plans(tmp_path):
    from deep_irl.app.export import export_run
    from deep_irl.app.train import compose_config, run

    cfg = compose_config(
        [
            "experiment=car_lattice",
            "debug=fast",
            "trainer.steps=2",
            "trainer.eval_every=0",
            "trainer.eval_train=false",
            "logger.enabled=false",
            "data.max_maps=10",
        ]
    )
    res = run(cfg, tmp_path / "run")
    m = res.metrics
    for key in (
        "test/success_rate",
        "test/mhd_cells",
        "test/heading_error_deg",
        "test/turn_share",
        "test/expert_reverse_share",
        "test/primitive_weight/reverse",
    ):
        assert key in m, key
    assert 0.0 <= m["test/success_rate"] <= 1.0 and m["test/reach_rate"] == 1.0
    card = export_run(tmp_path / "run", tmp_path / "export")
    lat = card["lattice"]
    assert set(lat["primitive_weights"]) == {"turn", "reverse", "heading_change"}
    from deep_irl.export.onnx_model import sha256

    assert lat["primitives_sha256"] == sha256(tmp_path / "export" / "primitives.json")
    assert json.loads((tmp_path / "export" / "model_card.json").read_text())["lattice"] == lat
    assert set(lat["primitive_costs"]) == {"turn", "reverse", "heading_change"}  # 16 headings: none collinear
    from deep_irl.data import load_dataset

    wall = tuple(
        int(v)
        for v in np.argwhere(
            ~load_dataset(Path(__file__).parents[1] / "data" / "car_lattice.npz").passable[1]
        )[0]
    )
    out = subprocess.run(
        [
            sys.executable, "-m", "deep_irl", "plan", f"export={tmp_path / 'export'}",
            "features=pkg://datasets/car_lattice.npz", "map_index=1", "start=[0,3,3]", f"goal=[{wall[0]},{wall[1]}]",
            f"out={tmp_path / 'p.png'}", "json=true",
        ],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 2 and f"goal cell ({wall[0]}, {wall[1]}) is impassable" in out.stdout, out.stdout
    out = subprocess.run(
        [
            sys.executable, "-m", "deep_irl", "plan", f"export={tmp_path / 'export'}",
            "features=pkg://datasets/car_lattice.npz", "path=3", f"out={tmp_path / 'p.png'}", "json=true",
        ],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["reachable"] and "expert_learned_cost" in r and (tmp_path / "p.png").stat().st_size > 10_000
    # the export's primitive file is checked against the card when the export is loaded
    from deep_irl.export.loader import ModelFileError, load_reward_model

    prim_file = tmp_path / "export" / "primitives.json"
    prim_file.write_text(prim_file.read_text().replace('"turning_radius": 1.0', '"turning_radius": 1.5'))
    with pytest.raises(ModelFileError, match=r"primitives.json: SHA-256 .* differs from the model card's"):
        load_reward_model(tmp_path / "export")
    prim_file.unlink()
    with pytest.raises(ModelFileError, match="primitive file is missing"):
        load_reward_model(tmp_path / "export")


def test_primitives_command_writes_a_readable_file(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "deep_irl", "primitives", "out=car8.json", "headings=8", "reverse=true"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    from deep_irl.mdp import read_primitives

    ps = read_primitives(tmp_path / "car8.json")
    assert ps.n_headings == 8 and ps.motion_model == "reeds_shepp" and len(ps) == 48


def test_lattice_model_config_is_checked():
    from deep_irl.app.config import TRAIN_RULES, ConfigError, check_config
    from deep_irl.app.train import compose_config

    check_config(compose_config(["experiment=car_lattice"]), TRAIN_RULES)
    with pytest.raises(
        ConfigError, match="model.cell='mlp' is not allowed: expected one of linear, cell_mlp, conv"
    ):
        check_config(compose_config(["experiment=car_lattice", "model.cell=mlp"]), TRAIN_RULES)
