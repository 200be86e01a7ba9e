"""docs/nav2.md's walk-through, by commands only, from a fresh wheel install in a folder outside
the checkout, with relative paths: a robot's map (as map_saver writes it) and its recordings (CSV
files, a ROS 2 bag folder, a ROS 1 bag) -> deep-irl-data -> deep-irl-train -> deep-irl-export ->
deep-irl-costmap (a cost map Nav2's map_server loads) -> deep-irl-plan, for the grid and, with a
primitive file of Nav2's pose spacing, for a car's pose lattice. Training is debug-sized
(debug=fast); everything else is as the page says. Slow (the install copies torch); CI runs it."""

import json

import numpy as np
import pytest
import yaml

from deep_irl.io.ros_map import cell_to_world, load_ros_map
from deep_irl.mdp import read_primitives
from deep_irl.testing.nav2_like import write_nav2_like
from deep_irl.testing.recordings import lattice_drive, write_bag, write_csv, write_map
from deep_irl.testing.shell import sh

H, W, RES, ORIGIN = 30, 40, 0.1, (-1.5, 2.0)
FAST = ["debug=fast", "trainer.threads=1", "trainer.image_every=0"]


def _site():
    p = np.ones((H, W), dtype=bool)
    p[[0, -1], :] = False
    p[:, [0, -1]] = False
    p[10:20, 16:22] = False  # a building
    p[24:27, 6:9] = False  # a hut
    return p


def _world(cells):
    r = np.array([c[0] for c in cells])
    c = np.array([c[1] for c in cells])
    x, y = cell_to_world(r, c, RES, ORIGIN, (H, W))
    return np.stack([x, y, np.zeros_like(x)], 1)


def _robot_files(user):
    """What a Nav2 robot's owner has: the map, drives recorded as CSV and as bags, a primitive file."""
    passable = _site()
    write_map(user / "maps", passable, RES, ORIGIN, "site")
    drives = [
        [(3, 3), (3, 30), (7, 36)],
        [(27, 3), (27, 12), (22, 14), (22, 30), (5, 36)],
        [(5, 5), (24, 12), (26, 36)],
        [(27, 20), (22, 25), (4, 26)],
        [(8, 36), (4, 14), (8, 3)],
        [(15, 3), (6, 10), (4, 24)],
    ]
    for i, cells in enumerate(drives[:4]):
        write_csv(user / "drives" / f"drive{i}.csv", _world(cells))
    write_bag(user / "drives" / "drive4", _world(drives[4]))  # ROS 2
    write_bag(
        user / "drives" / "drive5.bag", _world(drives[5]), ros1=True, msgtype="geometry_msgs/msg/PoseStamped"
    )
    write_nav2_like(
        user / "nav2" / "output.json", headings=8, turning_radius=0.5, resolution=RES, spacing=0.105
    )
    prims = read_primitives(user / "nav2" / "output.json")
    rng = np.random.default_rng(0)
    import torch

    from deep_irl.mdp import StateLatticeMDP

    states = StateLatticeMDP(torch.from_numpy(passable), prims).state_mask[0].numpy()
    poses_ok = np.argwhere(states)
    made = 0
    while made < 6:  # six drives between random viable poses and cells at least 1.5 m apart
        k, r, c = (int(v) for v in poses_ok[rng.integers(len(poses_ok))])
        gr, gc = (int(v) for v in poses_ok[rng.integers(len(poses_ok))][1:])
        if np.hypot(gr - r, gc - c) < 15:
            continue
        try:
            _, poses = lattice_drive(passable, prims, (k, r, c), (gr, gc), ORIGIN)
        except ValueError:
            continue
        noisy = poses + np.c_[rng.normal(0, 0.015, (len(poses), 2)), np.zeros(len(poses))]
        if made % 2:
            write_csv(user / "car" / f"car{made}.csv", noisy, yaw=True)
        else:
            write_bag(user / "car" / f"car{made}", noisy)
        made += 1


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")  # one worker builds the wheel, once
def test_from_a_robots_files_to_a_cost_map_and_a_plan_by_commands_only(installed, tmp_path):
    bin_ = installed.bin
    user = tmp_path / "my robot"
    _robot_files(user)

    def run(*args):
        return sh([bin_ / args[0], *args[1:]], cwd=user)

    # --- the grid
    out = run("deep-irl-data", "map=maps/site.yaml", "recordings=[drives]", "out=data/site.npz")
    assert "recordings: 6 read, 6 kept" in out and "-> data/site.npz" in out
    out = run("deep-irl-train", "data.path=data/site.npz", "hydra.run.dir=runs/site", *FAST)
    assert "held-out metrics:" in out
    out = run("deep-irl-export", "ckpt=runs/site")
    assert "runs/site/export/reward.onnx" in out
    card = json.loads((user / "runs" / "site" / "export" / "model_card.json").read_text())
    assert card["input"]["feature_extraction"]["source"] == "ros_map"
    out = run("deep-irl-costmap", "export=runs/site/export", "features=maps/site.yaml")
    assert "runs/site/costmaps/site.yaml" in out
    cost_yaml = user / "runs" / "site" / "costmaps" / "site.yaml"
    doc = yaml.safe_load(cost_yaml.read_text())
    assert doc["mode"] == "scale" and doc["resolution"] == RES and doc["origin"][:2] == list(ORIGIN)
    assert load_ros_map(cost_yaml).shape == (H, W)  # map_server's rules read it back
    (sx, sy), (gx, gy) = _world([(3, 3), (26, 36)])[:, :2]
    out = run(
        "deep-irl-plan",
        "costmap=runs/site/costmaps/site.yaml",
        "world=true",
        f"start=[{sx},{sy}]",
        f"goal=[{gx},{gy}]",
    )
    assert "path:" in out and (user / "runs" / "site" / "costmaps" / "site_plan.png").exists()

    # --- the pose lattice, with a primitive file of Nav2's pose spacing
    out = run(
        "deep-irl-data",
        "map=maps/site.yaml",
        "recordings=[car]",
        "primitives=nav2/output.json",
        "out=data/car.npz",
    )
    assert "recordings: 6 read, 6 kept" in out and "snapping error" in out
    out = run(
        "deep-irl-train", "experiment=car_lattice", "data.path=data/car.npz", "hydra.run.dir=runs/car", *FAST
    )
    assert "test/mhd_cells" in out
    out = run("deep-irl-export", "ckpt=runs/car")
    assert "runs/car/export/primitives.json" in out and "lattice: primitive costs turn" in out
    out = run("deep-irl-costmap", "export=runs/car/export", "features=maps/site.yaml")
    assert "runs/car/costmaps/site.yaml" in out
    sx, sy = _world([(4, 3)])[0, :2]
    out = run("deep-irl-plan", "export=runs/car/export", "features=maps/site.yaml", "world=true",
              f"start=[{sx},{sy},0.0]", f"goal=[{gx},{gy}]", "json=true", "save_path=runs/car/plan.npy")  # fmt: skip
    plan = json.loads(out.strip().splitlines()[-1])
    assert plan["reachable"] and (user / "runs" / "car" / "plans" / "site.png").exists()
    # drivable: every cell the plan's primitives sweep is free on the map
    steps = np.load(user / "runs" / "car" / "plan.npy")
    prims, passable = read_primitives(user / "runs" / "car" / "export" / "primitives.json"), _site()
    for k, r, c, a in steps[:-1].tolist():
        for dr, dc in prims.swept[int(prims.table[k, a])].tolist():
            assert passable[r + dr, c + dc]

    # everything landed in the user's folder
    assert sorted(p.name for p in user.iterdir()) == ["car", "data", "drives", "maps", "nav2", "runs"]
