"""Reward networks (shapes, normalisation, numpy predict, gradients) and the metrics on
hand-checked cases."""

import numpy as np
import pytest
import torch

from deep_irl.eval.metrics import (
    demo_nll,
    expected_value_difference,
    modified_hausdorff,
    planned_paths,
    visitation_l1,
)
from deep_irl.mdp import GridMDP
from deep_irl.planning import Trajectories, demo_log_likelihood, greedy_paths
from deep_irl.rewards import CellMLP, ConvReward, LinearReward


@pytest.mark.parametrize("cls", [LinearReward, CellMLP, ConvReward])
def test_reward_nets_map_features_to_rewards(cls):
    net = cls(3)
    x = torch.randn(2, 3, 5, 7)
    assert net(x).shape == (2, 5, 7)
    assert np.allclose(net.predict(x.numpy()), net(x).detach().numpy(), atol=1e-6)
    sa = cls(3, n_outputs=9)
    assert sa(x).shape == (2, 9, 5, 7)
    neg = cls(3, output="negative")
    torch.nn.init.normal_(next(p for n, p in neg.named_parameters() if "weight" in n))
    assert (neg(x) < 0).all()
    out = neg(x).sum()
    out.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in neg.parameters())
    with pytest.raises(ValueError, match="expected features"):
        net(torch.randn(2, 4, 5, 7))


def test_cell_networks_also_take_lattice_nodes_and_conv_does_not():
    x = torch.randn(2, 3, 11)
    assert CellMLP(3)(x).shape == (2, 11) and LinearReward(3)(x).shape == (2, 11)
    with pytest.raises(ValueError, match="grid"):
        ConvReward(3)(x)


def test_conv_pointwise_and_context_dropout_options():
    """``pointwise`` puts per-cell 1 x 1 layers before the 3 x 3 context; ``context_dropout`` drops
    context channels in training only. Shapes, eval determinism, defaults unchanged, a training step."""
    x = torch.randn(2, 9, 6, 5)
    torch.manual_seed(0)
    default = ConvReward(9, hidden=8, dilations=(1,))
    torch.manual_seed(0)
    explicit = ConvReward(9, hidden=8, dilations=(1,), pointwise=0, context_dropout=0.0)
    assert default.state_dict().keys() == explicit.state_dict().keys()
    assert all(
        torch.equal(a, b)
        for a, b in zip(default.state_dict().values(), explicit.state_dict().values(), strict=True)
    )
    net = ConvReward(9, hidden=8, dilations=(1,), pointwise=2, context_dropout=0.5)
    assert len([m for m in net.cell if isinstance(m, torch.nn.Conv2d)]) == 2
    assert net.context[0].in_channels == 8 and net.mix[0].in_channels == 8 + 8  # context + embedding skip
    assert net(x).shape == (2, 6, 5) and ConvReward(9, pointwise=1, n_outputs=4)(x).shape == (2, 4, 6, 5)
    torch.nn.init.normal_(net.head.weight)
    assert np.allclose(net.predict(x.numpy()), net.predict(x.numpy()))  # no dropout in eval mode
    net.train()
    assert not torch.allclose(net(x), net(x))  # dropout in training
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    before = [p.detach().clone() for p in net.parameters()]
    loss = (net(x) - 1.0).pow(2).mean()
    loss.backward()
    opt.step()
    assert all(torch.isfinite(p).all() for p in net.parameters())
    assert all(
        not torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True)
    )  # every layer learns
    with pytest.raises(ValueError, match="pointwise"):
        ConvReward(9, pointwise=-1)
    with pytest.raises(ValueError, match="context_dropout"):
        ConvReward(9, context_dropout=1.0)


def test_normalisation_is_fitted_on_masked_cells_and_stored_as_buffers():
    net = LinearReward(2)
    feats = torch.zeros(1, 2, 2, 2)
    feats[0, 0] = torch.tensor([[1.0, 3.0], [100.0, 100.0]])
    feats[0, 1] = 5.0
    mask = torch.tensor([[[True, True], [False, False]]])
    net.fit_normalization(feats, mask)
    assert torch.allclose(net.feature_mean, torch.tensor([2.0, 5.0]))
    assert torch.allclose(net.feature_std, torch.tensor([1.0, 1.0]))  # constant channel keeps std 1
    assert {"feature_mean", "feature_std"} <= set(net.state_dict())
    with torch.no_grad():
        net.linear.weight.fill_(1.0)
    assert torch.allclose(net(feats)[0, 0], torch.tensor([-1.0, 1.0]))


def test_modified_hausdorff_hand_checked():
    a = np.array([[0, 0], [0, 1], [0, 2]])
    b = np.array([[1, 0], [1, 1], [1, 2]])
    assert modified_hausdorff(a, b) == 1.0
    c = np.array([[0, 0], [0, 1], [0, 2], [0, 5]])  # one extra point 3 away from a's end
    assert abs(modified_hausdorff(a, c) - 0.75) < 1e-12  # max(0, (0 + 0 + 0 + 3) / 4)
    assert modified_hausdorff(a, a) == 0.0


def test_visitation_l1():
    d = torch.tensor([[[1.0, 0.0], [0.5, 0.5]]])
    e = torch.tensor([[[0.0, 1.0], [0.5, 0.5]]])
    assert visitation_l1(d, e).tolist() == [2.0]


def test_evd_is_zero_for_the_true_reward_and_positive_for_a_wrong_one():
    # A 1 x 5 corridor, reward +1 at the right end: the wrong reward sends the agent left.
    mdp = GridMDP(torch.ones(1, 1, 5, dtype=torch.bool), 4, invalid="stay")
    true = torch.tensor([[[0.0, 0.0, 0.0, 0.0, 1.0]]])
    wrong = torch.tensor([[[1.0, 0.0, 0.0, 0.0, 0.0]]])
    assert abs(float(expected_value_difference(mdp, true, true, 0.9))) < 1e-8
    evd = float(expected_value_difference(mdp, true, wrong, 0.9))
    # Hand-checked: optimal values 0.9^(4-c) / 0.1 from column c; the wrong policy goes left for
    # ever, so under the true reward it collects only the +1 of a start in column 4.
    expected = np.mean([0.9 ** (4 - c) / 0.1 for c in range(5)]) - 1 / 5
    assert abs(evd - expected) < 1e-6


def test_planned_paths_and_demo_nll():
    # . . .
    # . # .
    # . . G     cost 1 everywhere but (0, 1) and (0, 2), which cost 10: the best path from
    # (0, 0) to (2, 2) goes down the left column and along the bottom.
    passable = torch.ones(1, 3, 3, dtype=torch.bool)
    passable[0, 1, 1] = False
    goals = torch.zeros(1, 3, 3, dtype=torch.bool)
    goals[0, 2, 2] = True
    mdp = GridMDP(passable, 8, goals=goals)
    reward = -torch.ones(1, 3, 3)
    reward[0, 0, 1] = reward[0, 0, 2] = -10.0
    demos = Trajectories.from_lists([[0, 3, 6, 7, 8]])
    ((cells, reached),) = planned_paths(mdp, reward, demos)
    assert reached
    # (1, 0) -> (2, 1) would cut the wall's corner, so the path goes round: 5 cells, cost 5.
    assert cells.tolist() == [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]]
    # Over exactly its 5 states the demonstration is the only cheap goal-reaching path (NLL ~ 0);
    # planned over 6 steps it competes with paths that wait one step.
    assert demo_nll(mdp, reward, demos, horizon=5, reach_goal=True) < 1e-6
    demos.horizons = torch.tensor([6])
    nll = demo_nll(mdp, reward, demos, horizon=6, reach_goal=True)
    ll = demo_log_likelihood(mdp, reward, demos, horizon=6, reach_goal=True)
    assert abs(nll + float(ll[0])) < 1e-6 and nll > 0
    # Out of reach within the horizon: not reached.
    ((_, reached),) = planned_paths(mdp, reward, demos, search_factor=0.4)
    assert not reached


def _trimmed(p: torch.Tensor) -> torch.Tensor:
    """A rollout's states up to where it stopped (its last state once, not repeated)."""
    moved = torch.nonzero(p != p[-1])
    return p[: int(moved.max()) + 2] if len(moved) else p[:1]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_planned_paths_by_dijkstra_are_the_bounded_hard_plan(seed):
    # Rewards nowhere positive: Dijkstra's path (where it fits the steps) costs what value
    # iteration's bounded plan costs, and reaches a goal exactly when that plan does; the short
    # search factor leaves some paths to value iteration and some goals out of reach.
    g = torch.Generator().manual_seed(seed)
    B, H, W = 3, 9, 10
    passable = torch.rand(B, H, W, generator=g) > 0.25
    goals = torch.zeros(B, H, W, dtype=torch.bool)
    goals[:, 0, W - 1] = goals[:, H - 1, 0] = True
    passable |= goals
    mdp = GridMDP(passable, 8, goals=goals)
    reward = -torch.rand(B, H, W, generator=g, dtype=torch.float64) * 2
    reward[:, 4, :] = 0.0  # zero-cost cells: ties and free stays
    paths, maps = [], []
    for b in range(B):
        free = torch.nonzero(passable[b].flatten()).flatten()
        for j in torch.randint(len(free), (4,), generator=g).tolist():
            paths.append([int(free[j])] * int(torch.randint(2, 12, (1,), generator=g)))
            maps.append(b)  # only a demonstration's start and length matter here
    demos = Trajectories.from_lists(paths, batch=maps)
    missed = 0
    for factor in (2.0, 0.7):
        planned = planned_paths(mdp, reward, demos, search_factor=factor)
        steps = torch.ceil(demos.lengths.double() * factor).long().clamp(min=2)
        ref, ref_reached = greedy_paths(mdp, reward, demos.batch, demos.states[:, 0], steps, reach_goal=True)
        assert [ok for _, ok in planned] == ref_reached.tolist()
        T = int(steps.max())
        for i, ((cells, ok), b) in enumerate(zip(planned, maps, strict=True)):
            missed += not ok
            if ok:
                want = _trimmed(ref[i, T - int(steps[i]) :])
                assert len(cells) <= int(steps[i])
                got_cost = float(reward[b][cells[:, 0], cells[:, 1]].sum())
                assert abs(got_cost - float(reward[b].flatten()[want].sum())) < 1e-9
    assert missed > 0
