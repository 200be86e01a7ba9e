"""Cost maps (deep_irl.export.costmap): convention, Nav2-loadable files, reader, planner,
deep-irl-plan on them, plot."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from PIL import Image

from deep_irl.export.costmap import (
    CostMap,
    costmap_path_cost,
    load_costmap,
    path_length,
    plan_on_costmap,
    reward_to_cost,
    save_costmap,
    value_pixels,
)
from deep_irl.io.ros_map import RosMapError
from deep_irl.mdp.grid import MOVES_4, MOVES_8
from deep_irl.plotting import plot_plan


def nav2_scale_values(pixels: np.ndarray, doc: dict) -> np.ndarray:
    """Nav2 map_io's scale rule for an 8-bit grey opaque image, written out independently."""
    shade = pixels.astype(np.float64) / 255.0
    occ = shade if doc["negate"] else 1.0 - shade
    f, o = doc["free_thresh"], doc["occupied_thresh"]
    mid = np.rint((occ - f) / (o - f) * 100.0)
    return np.where(occ > o, 100, np.where(occ < f, 0, mid)).astype(int)


def assert_moves(path, passable, moves=MOVES_8):
    for k in range(1, len(path)):
        (pr, pc), (r, c) = path[k - 1], path[k]
        dr, dc = int(r - pr), int(c - pc)
        assert (dr, dc) in moves[1:]
        assert passable[r, c]
        if dr and dc:
            assert passable[pr + dr, pc] and passable[pr, pc + dc]


# ---------------------------------------------------------------------- reward -> cost
def test_reward_to_cost_by_hand():
    reward = np.array([[1.0, -2.0, 0.5], [9.0, 0.0, -1.0]])
    passable = np.array([[True, True, True], [False, True, True]])
    cost, info = reward_to_cost(reward, passable)
    # offset = max passable reward = 1.0 (the 9.0 sits on a wall)
    assert info["offset"] == 1.0 and info["scale"] == 1.0 and info["floor"] == 0.0
    expected = np.array([[0.0, 3.0, 0.5], [np.inf, 1.0, 2.0]])
    assert np.array_equal(cost, expected)
    assert info["cost_min"] == 0.0 and info["cost_max"] == 3.0
    cost2, info2 = reward_to_cost(reward, passable, scale=2.0, floor=0.1)
    assert np.allclose(cost2[passable], 0.1 + 2.0 * (1.0 - reward[passable]))
    assert "formula" in info2
    with pytest.raises(ValueError, match="offset"):
        reward_to_cost(reward, passable, offset=0.0)
    with pytest.raises(ValueError, match="finite"):
        reward_to_cost(np.where(passable, np.nan, 0.0), passable)


# ---------------------------------------------------------------------- files
def example_cost():
    cost = np.array(
        [[0.0, 0.5, 1.0, 2.0], [np.inf, 3.0, 1.0 / 99, 0.2], [4.0, np.inf, 0.0, 1.5]], dtype=np.float64
    )
    return cost


def test_pgm_yaml_pair_read_by_independent_reader(tmp_path):
    cost = example_cost()
    scaling = {
        "formula": "cost = floor + scale * (offset - reward)",
        "offset": 2.5,
        "scale": 1.0,
        "floor": 0.0,
    }
    info = save_costmap(tmp_path / "cm", cost, resolution=0.05, origin=(-12.5, 3.25), scaling=scaling)
    assert info["encoding"]["cost_max"] == 4.0 and info["reward_to_cost"]["offset"] == 2.5
    # --- independent reading: PyYAML + PIL, not deep_irl's reader
    text = (tmp_path / "cm.yaml").read_text()
    doc = yaml.safe_load(text)
    assert doc["image"] == "cm.pgm"
    assert doc["mode"] == "scale" and doc["negate"] == 0
    assert doc["resolution"] == 0.05
    assert doc["origin"] == [-12.5, 3.25, 0.0]
    assert 0.0 <= doc["free_thresh"] < doc["occupied_thresh"] <= 1.0
    assert "offset = 2.5" in text and text.startswith("#")  # the scaling, in comments too
    raw = (tmp_path / "cm.pgm").read_bytes()
    assert raw.startswith(b"P5")
    with Image.open(tmp_path / "cm.pgm") as im:
        assert im.mode == "L" and im.size == (4, 3)  # (width, height)
        pixels = np.asarray(im).astype(int)
    # occupancy values the cost encodes: rint(98 * cost / cost_max), 100 where impassable (99 is Nav2's inscribed)
    finite = np.isfinite(cost)
    expected = np.full(cost.shape, 100)
    expected[finite] = np.rint(98 * cost[finite] / 4.0)
    assert expected.tolist() == [[0, 12, 24, 49], [100, 74, 0, 5], [98, 100, 0, 37]]
    assert not np.any(expected == 99)  # Nav2 reads 99 as inscribed (253)
    # pixel formula from the YAML comment, and Nav2's scale rule gives the values back
    f, o = doc["free_thresh"], doc["occupied_thresh"]
    want_px = np.where(expected == 100, 0, 255 - np.floor(255 * (f + expected / 100 * (o - f)) + 0.5))
    assert np.array_equal(pixels, want_px)
    assert np.array_equal(nav2_scale_values(pixels, doc), expected)
    # impassable = black, and higher cost = darker
    assert np.all(pixels[~finite] == 0) and pixels[0, 0] == 255
    order = np.argsort(cost[finite], kind="stable")
    assert np.all(np.diff(pixels[finite][order]) <= 0)
    # the exact costs
    npy = np.load(tmp_path / "cm.npy")
    assert npy.dtype == np.float32 and np.array_equal(np.isinf(npy), ~finite)
    assert np.allclose(npy[finite], cost[finite])


def test_value_pixels_round_trip_through_nav2_rule():
    px = value_pixels()
    doc = {"negate": 0, "free_thresh": 0.001, "occupied_thresh": 0.999}
    assert np.array_equal(nav2_scale_values(px, doc), np.arange(101))
    assert len(set(px.tolist())) == 101 and px[0] == 255 and px[100] == 0


def test_load_costmap_variants(tmp_path):
    cost = example_cost()
    save_costmap(tmp_path / "cm", cost, resolution=0.1, origin=(1.0, 2.0))
    exact = load_costmap(tmp_path / "cm.yaml")
    assert exact.resolution == 0.1 and exact.origin == (1.0, 2.0)
    assert np.array_equal(np.isinf(exact.cost), np.isinf(cost))
    assert np.allclose(exact.cost[np.isfinite(cost)], cost[np.isfinite(cost)], atol=1e-6)
    decoded = load_costmap(tmp_path / "cm.yaml", prefer_npy=False)
    finite = np.isfinite(cost)
    assert np.array_equal(np.isfinite(decoded.cost), finite)
    assert np.max(np.abs(decoded.cost[finite] - cost[finite])) <= 0.5 * 4.0 / 98 + 1e-9
    bare = load_costmap(tmp_path / "cm.npy")  # georeferenced by cm.yaml beside it
    assert bare.resolution == 0.1 and bare.origin == (1.0, 2.0)
    np.save(tmp_path / "alone.npy", np.ones((2, 3), dtype=np.float32))
    alone = load_costmap(tmp_path / "alone.npy")
    assert alone.resolution == 1.0 and alone.origin == (0.0, 0.0)
    # a plain map_server occupancy map is a cost map too: cost = value, 100 / unknown impassable
    Image.fromarray(np.array([[255, 0, 205]], dtype=np.uint8)).save(tmp_path / "occ.pgm")
    (tmp_path / "occ.yaml").write_text(
        "image: occ.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    occ = load_costmap(tmp_path / "occ.yaml")
    assert occ.cost.tolist() == [[0.0, np.inf, np.inf]]
    np.save(tmp_path / "neg.npy", -np.ones((2, 2)))
    with pytest.raises(RosMapError, match="neg.npy"):
        load_costmap(tmp_path / "neg.npy")
    with pytest.raises(RosMapError, match="missing.npy"):
        load_costmap(tmp_path / "missing.npy")


# ---------------------------------------------------------------------- planning
def wall_costmap():
    """5 x 7, cost 1; column 3 costs 100 except at the bottom row (a gap of cost 1)."""
    cost = np.ones((5, 7))
    cost[0:4, 3] = 100.0
    return cost


def test_detour_around_high_cost_wall():
    cost = wall_costmap()
    path = plan_on_costmap(cost, (0, 0), (0, 6))
    # Through the wall: 7 cells, 6 + 100 = 106. Via the gap (4, 3): 4 moves down-right, 4 up-right:
    # 9 cells of cost 1 = 9. Column 3 must be visited, and every cell on it but (4, 3) costs 100.
    assert costmap_path_cost(cost, path) == 9.0
    assert len(path) == 9 and (path == (4, 3)).all(1).any()
    assert_moves(path, np.isfinite(cost))
    # 4-connected: 7 + 7 moves, 15 cells = 15
    path4 = plan_on_costmap(cost, (0, 0), (0, 6), connectivity=4)
    assert costmap_path_cost(cost, path4) == 15.0 and len(path4) == 15
    assert_moves(path4, np.isfinite(cost), MOVES_4)
    # a cheap wall (cost 2) is crossed: 7 cells, 6 + 2 = 8 < 9
    cheap = cost.copy()
    cheap[0:4, 3] = 2.0
    assert costmap_path_cost(cheap, plan_on_costmap(cheap, (0, 0), (0, 6))) == 8.0


def test_no_corner_cutting_through_impassable_wall():
    cost = np.ones((3, 5))
    cost[0:2, 2] = np.inf
    cost[2, 2] = 5.0
    path = plan_on_costmap(cost, (0, 0), (0, 4))
    # (1, 1) -> (2, 2) would cut the corner of (1, 2): the path has to step (2, 1) -> (2, 2) -> (2, 3):
    # (0,0) (1,0)|(1,1) (2,1) (2,2) (2,3) (1,3)|(1,4) (0,4): 7 cells, 6 * 1 + 5 = 11 (9 with corner cutting).
    assert costmap_path_cost(cost, path) == 11.0 and len(path) == 7
    assert_moves(path, np.isfinite(cost))
    blocked = np.ones((3, 3))
    blocked[0, 1] = blocked[1, 0] = np.inf
    assert plan_on_costmap(blocked, (0, 0), (2, 2)) is None  # the only way out is a cut corner
    with pytest.raises(ValueError, match="impassable"):
        plan_on_costmap(blocked, (0, 1), (2, 2))


def test_world_coordinates_and_length(tmp_path):
    res, origin = 0.2, (-1.0, 0.5)
    cm = CostMap(wall_costmap(), res, origin)
    x0, y0 = cm.cell_to_world(0, 0)
    x1, y1 = cm.cell_to_world(0, 6)
    path = plan_on_costmap(cm, (float(x0), float(y0)), (float(x1), float(y1)), world=True)
    assert costmap_path_cost(cm, path) == 9.0
    assert path_length(path, res) == pytest.approx(res * (2 + 6 * np.sqrt(2)))  # 8 moves, 6 diagonal
    with pytest.raises(ValueError, match="off the cost map"):
        plan_on_costmap(cm, (100.0, 0.0), (float(x1), float(y1)), world=True)


# ---------------------------------------------------------------------- deep-irl-plan and figure
def _plan(tmp_path, monkeypatch, *overrides):
    from deep_irl.app.plan import run_plan
    from deep_irl.app.train import compose_config

    monkeypatch.chdir(tmp_path)
    return run_plan(compose_config(list(overrides), name="plan"))


def test_plan_command_on_a_yaml_pair(tmp_path, capsys, monkeypatch):
    res, origin = 0.2, (-1.0, 0.5)
    cm = CostMap(wall_costmap(), res, origin)
    cm.save(tmp_path / "wall")
    xs, ys = cm.cell_to_world(np.array([0, 4, 0]), np.array([0, 3, 6]))
    (tmp_path / "expert.csv").write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in zip(xs, ys, strict=True)))
    _plan(
        tmp_path,
        monkeypatch,
        "costmap=wall.yaml",
        "start=[0,0]",
        "goal=[0,6]",
        "out=out/plan.png",
        "expert=expert.csv",
    )
    out = capsys.readouterr().out
    assert "9 cells" in out and "cost 9" in out and "expert: 9 cells" in out and "out/plan.png" in out
    with Image.open(tmp_path / "out" / "plan.png") as im:
        assert im.format == "PNG" and im.size[0] > 100
    world = ["costmap=wall.npy", "world=true", f"start=[{xs[0]},{ys[0]}]", f"goal=[{xs[2]},{ys[2]}]", "plot=false",
             "json=true", "save_path=p.npy"]  # fmt: skip
    _plan(tmp_path, monkeypatch, *world)
    result = json.loads(capsys.readouterr().out)
    assert (
        result["cost"] == 9.0
        and result["cells"] == 9
        and result["length_m"] == pytest.approx(res * (2 + 6 * np.sqrt(2)))
    )
    assert np.load(tmp_path / "p.npy").shape == (9, 2)
    blocked = np.ones((3, 3))
    blocked[:, 1] = np.inf
    np.save(tmp_path / "blocked.npy", blocked)
    for goal, code, said in (
        ("[0,2]", 4, "no path from"),
        ("[0,1]", 2, "goal (0, 1) is on an impassable cell"),
    ):
        run = subprocess.run(
            [sys.executable, "-m", "deep_irl", "plan", "costmap=blocked.npy", "start=[0,0]", f"goal={goal}", "plot=false"],
            capture_output=True, text=True, cwd=tmp_path,
        )  # fmt: skip
        assert run.returncode == code and said in run.stdout, run.stdout + run.stderr


def test_plot_plan_writes_png(tmp_path):
    cost = wall_costmap()
    cost[0, 0:2] = np.inf
    path = plan_on_costmap(cost, (1, 0), (0, 6))
    feats = np.stack([np.isfinite(cost).astype(np.float32), cost.astype(np.float32)])
    out = plot_plan(
        feats, cost, path, expert_path=np.array([[1, 0], [2, 1], [3, 2]]), out_png=tmp_path / "a.png"
    )
    with Image.open(out) as im:
        assert im.format == "PNG"
    out2 = plot_plan(None, CostMap(cost), None, None, tmp_path / "sub" / "b.png", title="empty")
    assert out2.exists()
