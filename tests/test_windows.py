"""Windows around demonstrations: each window holds its path, the source map's features, goals,
true reward and world coordinates; with a margin of at least the horizon no path can reach the
border, so the window's MaxEnt model is the full map's exactly (loss, visitations); a run with
data.windows windows its training maps only."""

import numpy as np
import pytest
import torch

from deep_irl.data import DatasetError, Problem
from deep_irl.data.windows import demonstration_windows
from deep_irl.data.worlds import make_navigation
from deep_irl.planning import PlannerSpec, maxent_loss


@pytest.fixture(scope="module")
def world():
    return make_navigation(
        n_terrains=2, size=40, goals_per_terrain=2, paths_per_goal=(2, 3), seed=3, max_separation_m=8.0
    )


def test_each_window_holds_its_path_and_the_source_crop(world):
    win = demonstration_windows(world, 3)
    assert win.n_maps == len(world) == len(win)
    for j, (r0, r1, c0, c1) in enumerate(b[1:] for b in win.meta["windows"]["map_r0_r1_c0_c1"]):
        m = int(world.traj_map[j])
        assert np.array_equal(win.trajectories[j] + [r0, c0], world.trajectories[j])
        assert np.array_equal(win.features[j], world.features[m][:, r0 : r1 + 1, c0 : c1 + 1])
        assert np.array_equal(win.goals[j], world.goals[m][r0 : r1 + 1, c0 : c1 + 1])
        cells = world.trajectories[j]
        assert r0 == max(cells[:, 0].min() - 3, 0) and c1 == min(cells[:, 1].max() + 3, 39)
        # the same cell has the same world coordinates in the window and the map (ROS rule)
        H = world.passable[m].shape[0]
        x_map = world.origin[m][0] + (c0 + 0.5) * world.cell_size[m]
        y_map = world.origin[m][1] + (H - 1 - r1 + 0.5) * world.cell_size[m]
        # the window's cell (r1 - r0, 0) is the map's (r1, c0): its bottom-left corner
        assert np.isclose(win.origin[j][0] + 0.5 * win.cell_size[j], x_map)
        assert np.isclose(win.origin[j][1] + 0.5 * win.cell_size[j], y_map)
    assert sum(p.size for p in win.passable) < sum(world.passable[int(m)].size for m in world.traj_map)


def test_a_margin_of_the_horizon_gives_the_full_maps_model(world):
    """No path of T steps from a demonstration's start reaches a border T cells away: the window's
    loss and visitations equal the full map's (float64)."""
    one = world.keep_trajectories(np.arange(len(world)) == 0)  # one demonstration, on map 0
    T = len(one.trajectories[0]) + 2
    spec = PlannerSpec(horizon=T)
    full = Problem(one.subset([int(one.traj_map[0])]), spec)
    win = Problem(demonstration_windows(one, T), spec)
    bf, bw = full.batch(), win.batch()
    r0, _, c0, _ = win.dataset.meta["windows"]["map_r0_r1_c0_c1"][0][1:]
    h, w = bw.features.shape[-2:]
    reward_full = -torch.from_numpy(
        np.random.default_rng(1).uniform(0.1, 1.0, size=bf.features.shape[-2:])
    ).unsqueeze(0)
    reward_win = reward_full[:, r0 : r0 + h, c0 : c0 + w].clone()
    lf, df = maxent_loss(
        bf.mdp, reward_full, bf.expert.double(), bf.starts, return_details=True, **bf.planner_args()
    )
    lw, dw = maxent_loss(
        bw.mdp, reward_win, bw.expert.double(), bw.starts, return_details=True, **bw.planner_args()
    )
    assert abs(float(lf) - float(lw)) < 1e-9
    vis_full = df["visitation"][:, r0 : r0 + h, c0 : c0 + w]
    assert torch.allclose(vis_full, dw["visitation"], atol=1e-9)
    assert float(df["visitation"].sum()) == pytest.approx(float(dw["visitation"].sum()), abs=1e-9)


def test_a_run_windows_its_training_maps_only(tmp_path):
    from deep_irl.app.common import load_splits
    from deep_irl.app.train import compose_config

    cfg = compose_config(["data.windows=4", "data.max_maps=12"])
    train, val, test = load_splits(cfg)
    assert "windows" in train.meta and "windows" not in val.meta and "windows" not in test.meta
    assert train.n_maps == len(train)
    with pytest.raises(DatasetError, match="margin must be >= 0"):
        demonstration_windows(train, -1)
