"""Real recordings: demonstrations cut short before their goal are truncated paths (their
likelihood up to where they stop), checked against brute-force path enumeration; walled-off
goals are refused at load; data.incomplete=truncate|drop|error."""

import logging
import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from deep_irl.data import DatasetError, Problem
from deep_irl.data.rules import apply_incomplete
from deep_irl.eval.split_metrics import evaluate_split
from deep_irl.planning import PlannerSpec
from deep_irl.rewards import CellMLP
from deep_irl.testing.faults import tiny_grid
from deep_irl.training.loop import FitSettings, objective_step


class Fixed(torch.nn.Module):
    """A 'network' that returns a given reward (B, H, W)."""

    def __init__(self, reward):
        super().__init__()
        self.reward = reward

    def forward(self, features):
        return self.reward


def cut(ds, j, keep):
    ds.trajectories[j] = ds.trajectories[j][:keep]
    return ds


def brute_force_prefix_nll(passable, goal, reward, prefix, steps):
    """-log P(the path starts with ``prefix``) under the MaxEnt distribution over the paths from
    prefix[0] that reach ``goal`` within ``steps`` states (stay or 8 moves, no corner cutting),
    P(path) proportional to exp(sum of the rewards of its cells): every such path enumerated."""
    H, W = passable.shape
    moves = [(0, 0)] + [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]

    def ok(r, c, dr, dc):
        rr, cc = r + dr, c + dc
        if not (0 <= rr < H and 0 <= cc < W and passable[rr, cc]):
            return False
        return not (dr and dc) or (passable[r + dr, c] and passable[r, c + dc])

    total, with_prefix = 0.0, 0.0

    def walk(path, score):
        nonlocal total, with_prefix
        r, c = path[-1]
        if (r, c) == goal:
            w = math.exp(score)
            total += w
            if path[: len(prefix)] == prefix:
                with_prefix += w
            return
        if len(path) == steps:
            return
        for dr, dc in moves:
            if ok(r, c, dr, dc):
                walk(path + [(r + dr, c + dc)], score + reward[r + dr, c + dc])

    walk([prefix[0]], reward[prefix[0]])
    return -math.log(with_prefix / total)


@pytest.mark.parametrize("keep", [1, 2, 3])
@pytest.mark.parametrize("objective", ["visitation", "likelihood"])
def test_a_cut_demonstration_is_its_prefix_likelihood(keep, objective):
    """On a 3 x 4 map the objective of a path cut after ``keep`` cells equals the brute-force
    -log P(prefix) over every goal-reaching path (float64; no NaN, no -inf)."""
    passable = np.ones((3, 4), dtype=bool)
    passable[1, 1] = False
    goal = np.zeros((3, 4), dtype=bool)
    goal[2, 3] = True
    full = np.array([[0, 0], [0, 1], [0, 2], [1, 3], [2, 3]])
    ds = tiny_grid(
        features=[np.zeros((3, 3, 4), np.float32)],
        passable=[passable],
        goals=[goal],
        trajectories=[full[:keep]],
        traj_map=[0],
    )
    problem = Problem(ds, PlannerSpec(reach_goal=True, horizon_factor=1.0))
    b = problem.batch()
    assert b.cut_starts is not None and not bool(b.complete[0])
    r = -torch.tensor(np.random.default_rng(keep).random((1, 3, 4)) + 0.2)
    _, loss, _ = objective_step(Fixed(r), b, FitSettings(steps=1, batch_maps=1, objective=objective))
    # the planned horizon as the Problem chose it: the kept cells plus the fewest moves left
    steps = int(b.demos.planned_steps[0])
    ref = brute_force_prefix_nll(
        passable, (2, 3), r[0].numpy(), [tuple(x) for x in full[:keep].tolist()], steps
    )
    assert math.isfinite(float(loss)) and float(loss) == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_cut_demonstrations_on_the_shipped_maps_give_a_finite_loss_and_gradient():
    from deep_irl.app.common import resolve_path
    from deep_irl.data import load_dataset

    ds = load_dataset(resolve_path("pkg://datasets/navigation.npz")).subset(range(8))
    for j in (0, 3):
        L = len(ds.trajectories[j])
        ds.trajectories[j] = ds.trajectories[j][: L // 2]
        ds.actions[j] = ds.actions[j][: L // 2]  # an action recorded at the cell it stops at too
    problem = Problem(ds, PlannerSpec(reach_goal=True, horizon_factor=1.5))
    model = CellMLP(problem.n_channels, hidden=8, depth=1, output="negative")
    model.fit_normalization(problem.features, problem.mdp.state_mask)
    b = problem.batch()
    losses = []
    for objective in ("visitation", "likelihood"):
        model.zero_grad()
        _, loss, _ = objective_step(model, b, FitSettings(steps=1, batch_maps=8, objective=objective))
        loss.backward()
        assert math.isfinite(loss.item())
        assert all(torch.isfinite(p.grad).all() for p in model.parameters())
        losses.append(loss.item())
    assert losses[0] == pytest.approx(losses[1], rel=1e-4)  # one objective, two ways to compute it
    metrics = evaluate_split(model, problem, batch_size=8)
    assert math.isfinite(metrics["nll"]) and metrics["n_incomplete_demos"] == 2


def test_a_demonstration_walled_off_from_its_goal_is_refused_at_load(tmp_path):
    passable = np.ones((5, 6), dtype=bool)
    passable[:, 3] = False  # a wall from top to bottom: the left half never reaches the goal
    goals = [np.zeros((5, 6), bool), np.zeros((5, 6), bool)]
    goals[0][2, 5] = True
    goals[1][4, 0] = True
    with pytest.raises(DatasetError, match="walled off") as e:
        tiny_grid(
            passable=[passable, np.ones((5, 6), bool)],
            goals=goals,
            trajectories=[
                np.array([[2, 0], [1, 1]]),
                np.array([[0, 5], [1, 4], [2, 3], [3, 2], [4, 1], [4, 0]]),
            ],
            traj_map=[0, 1],
            source=str(tmp_path / "walled.npz"),
        )
    assert "trajectory 0 on map 0 stops at (1, 1) before its goal (2, 5)" in str(e.value)
    assert str(tmp_path / "walled.npz") in str(e.value)


@pytest.mark.parametrize("policy", ["truncate", "drop", "error"])
def test_incomplete_policy_counts_and_applies(policy, caplog):
    ds = cut(tiny_grid(source="rec.npz"), 1, 3)
    if policy == "error":
        with pytest.raises(DatasetError, match="1 of 3 demonstrations stop before their map's goal") as e:
            apply_incomplete(ds, policy)
        assert "rec.npz" in str(e.value) and "trajectory 1 on map 0 ends at (4, 3)" in str(e.value)
        return
    with caplog.at_level(logging.WARNING, logger="deep_irl"):
        out = apply_incomplete(ds, policy)
    assert "rec.npz: 1 of 3 demonstrations stop before their goal" in caplog.text
    assert len(out) == (3 if policy == "truncate" else 2) and out.incomplete().sum() == (policy == "truncate")


def test_the_default_config_truncates():
    from deep_irl.app.train import compose_config

    assert compose_config([]).data.incomplete == "truncate"
    assert OmegaConf.select(compose_config(["experiment=objectworld"]), "data.incomplete") == "truncate"


def test_reach_goal_on_a_map_without_a_goal_is_a_clear_error():
    goals = [np.zeros((5, 6), bool), np.zeros((5, 6), bool)]
    goals[1][4, 0] = True
    ds = tiny_grid(
        goals=goals, trajectories=[np.array([[0, 0], [0, 1]]), np.array([[4, 1], [4, 0]])], traj_map=[0, 1]
    )
    with pytest.raises(ValueError, match="map 0 .* has demonstrations and no goal cell"):
        Problem(ds, PlannerSpec(reach_goal=True))


def test_an_integer_horizon_too_short_for_a_cut_demonstration_is_a_clear_error():
    ds = cut(tiny_grid(), 2, 2)  # map 1: stops 7 moves before its goal
    with pytest.raises(
        ValueError,
        match="trajectory 2 stops 7 moves before its goal and needs a horizon of 9 states, more than horizon=8",
    ):
        Problem(ds, PlannerSpec(horizon=8, reach_goal=True))
