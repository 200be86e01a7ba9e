"""The finite-horizon likelihood gradient (one forward pass from signed start mass, no graph)
equals autograd through log-space soft value iteration (float64, 1e-9) and finite differences,
on grids (4/8-connected, slip, goals, reach_goal, state and state-action rewards), TTC-like
tabular lattices (stochastic), pose lattices, with and without recorded actions; the same with
a memory budget that keeps only checkpoints; and its value is demo_log_likelihood's."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP, generate_primitives, move_index
from deep_irl.planning import Trajectories, demo_log_likelihood, least_cost_path
from deep_irl.planning.likelihood import UnreachableDemonstrationError, finite_nll
from deep_irl.testing import random_grid, random_lattice

TINY_BUDGET = 1e-9  # GiB: forces checkpoints on every test problem
pytestmark = pytest.mark.filterwarnings("ignore::deep_irl.planning.checkpoints.MemoryBudgetWarning")


def _walks(rng, mdp, b, n, max_len, with_actions, drop, goal_stop=True):
    """Random walks of available actions on map b (ending at a goal when they reach one)."""
    states, actions = [], []
    live = (mdp.state_mask[b] & ~mdp.terminal[b]).reshape(-1).numpy()
    cells = np.flatnonzero(live)
    for _ in range(n):
        seq, acts = [int(rng.choice(cells))], []
        for _ in range(int(rng.integers(1, max_len))):
            if mdp.terminal[b].reshape(-1)[seq[-1]] and goal_stop:
                break
            nxt, prob = mdp.successors_at(torch.tensor([b]), torch.tensor([seq[-1]]))
            avail = np.flatnonzero(prob[0].sum(-1).numpy() > 0)
            a = int(rng.choice(avail))
            j = int(rng.choice(np.flatnonzero(prob[0, a].numpy() > 0)))
            acts.append(-1 if rng.random() < drop else a)
            seq.append(int(nxt[0, a, j]))
        term = bool(mdp.terminal[b].reshape(-1)[seq[-1]])
        if with_actions and not term and rng.random() < 0.5:  # a final recorded action, sometimes
            nxt, prob = mdp.successors_at(torch.tensor([b]), torch.tensor([seq[-1]]))
            avail = np.flatnonzero(prob[0].sum(-1).numpy() > 0)
            acts.append(int(avail[0]) if len(avail) else -1)
        states.append(seq)
        actions.append(acts)
    return states, actions


def _demos(rng, mdp, B, with_actions, n=3, max_len=5, drop=0.3):
    states, actions, batch = [], [], []
    for b in range(B):
        s, a = _walks(rng, mdp, b, n, max_len, with_actions, drop)
        states += s
        actions += a
        batch += [b] * len(s)
    return Trajectories.from_lists(states, batch=batch, actions=actions if with_actions else None)


def _check(mdp, r, demos, w, T, gamma=1.0, reach_goal=False, memory_gb=None, method="auto"):
    """finite_nll against autograd through demo_log_likelihood (log space, float64)."""
    r = r.detach().requires_grad_(True)
    ll = demo_log_likelihood(mdp, r, demos, horizon=T, gamma=gamma, reach_goal=reach_goal)
    ref = -(ll * w).sum()
    (g_ref,) = torch.autograd.grad(ref, r)
    loss = finite_nll(
        mdp, r, demos, w, horizon=T, gamma=gamma, reach_goal=reach_goal, memory_gb=memory_gb, method=method
    )
    (g,) = torch.autograd.grad(loss, r)
    assert abs(float(loss.detach()) - float(ref.detach())) < 1e-9 * max(1.0, abs(float(ref.detach())))
    assert torch.allclose(g, g_ref, atol=1e-9, rtol=1e-9), float((g - g_ref).abs().max())
    return loss, g


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.sampled_from([4, 8]),
    st.sampled_from([0.0, 0.3]),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.sampled_from([1.0, 0.9]),
)
def test_gradient_equals_autograd_on_grids(
    seed, connectivity, slip, state_action, with_actions, goals, gamma
):
    rng = np.random.default_rng(seed)
    B, A, T = 2, connectivity + 1, 7
    masks = [random_grid(rng, 4, 5, goal_prob=0.15 if goals else 0.0) for _ in range(B)]
    passable = torch.from_numpy(np.stack([m[0] for m in masks]))
    goal = torch.from_numpy(np.stack([m[1] for m in masks])) if goals else None
    invalid = "stay" if slip else str(rng.choice(["mask", "stay"]))
    mdp = GridMDP(passable, connectivity, invalid=invalid, slip=slip, goals=goal)
    demos = _demos(rng, mdp, B, with_actions)
    w = torch.from_numpy(rng.uniform(0.1, 1.0, size=len(demos)))
    shape = (B, A, 4, 5) if state_action else (B, 4, 5)
    r = torch.from_numpy(rng.normal(size=shape))
    _check(mdp, r, demos, w, T, gamma=gamma)
    _check(mdp, r, demos, w, T, gamma=gamma, memory_gb=TINY_BUDGET)


def test_gradient_with_reach_goal():
    """reach_goal: only goal-reaching paths count (V_T = -inf); demonstrations end at the goal."""
    rng = np.random.default_rng(11)
    passable = torch.ones(2, 5, 6, dtype=torch.bool)
    passable[0, 2, 1:5] = False
    goals = torch.zeros_like(passable)
    goals[0, 4, 5] = goals[1, 0, 0] = True
    mdp = GridMDP(passable, 8, goals=goals)
    states, actions, batch = [], [], []
    for b, goal in ((0, (4, 5)), (1, (0, 0))):
        cells = np.argwhere(passable[b].numpy() & ~goals[b].numpy())
        for i in rng.permutation(len(cells))[:3]:
            path = least_cost_path(passable[b].numpy(), np.ones((5, 6)), tuple(cells[i]), goal)
            states.append((path[:, 0] * 6 + path[:, 1]).tolist())
            actions.append([move_index(int(dr), int(dc)) for dr, dc in np.diff(path, axis=0)])
            batch.append(b)
    demos = Trajectories.from_lists(states, batch=batch, actions=actions)
    w = torch.full((len(demos),), 0.5, dtype=torch.float64)
    r = -torch.from_numpy(rng.uniform(0.1, 1.0, size=(2, 5, 6)))
    T = demos.max_length + 2
    _check(mdp, r, demos, w, T, reach_goal=True)
    _check(mdp, r, demos, w, T, reach_goal=True, memory_gb=TINY_BUDGET)


@pytest.mark.parametrize("n_outcomes", [1, 2])
@pytest.mark.parametrize("with_actions", [False, True])
def test_gradient_on_tabular_lattices(n_outcomes, with_actions):
    rng = np.random.default_rng(5 + n_outcomes)
    lat = random_lattice(rng, n_states=9, n_actions=3, n_outcomes=n_outcomes, terminal_prob=0.2)
    as_t = lambda k: None if lat[k] is None else torch.from_numpy(lat[k])  # noqa: E731
    mdp = TabularMDP(as_t("next_state"), as_t("prob"), as_t("available"), as_t("terminal"), batch_size=2)
    demos = _demos(rng, mdp, 2, with_actions)
    w = torch.from_numpy(rng.uniform(0.1, 1.0, size=len(demos)))
    for shape in ((2, 9), (2, 3, 9)):
        r = torch.from_numpy(rng.normal(size=shape))
        _check(mdp, r, demos, w, 6)
        _check(mdp, r, demos, w, 6, memory_gb=TINY_BUDGET)


def test_gradient_on_a_pose_lattice_with_goal_cells():
    rng = np.random.default_rng(2)
    prims = generate_primitives(8, 1.0, 0.5, turns=(1,), reverse=True)
    passable = torch.ones(2, 7, 7, dtype=torch.bool)
    passable[1, 3, 2:5] = False
    goal_cells = torch.zeros_like(passable)
    goal_cells[:, 6, 6] = True
    mdp = StateLatticeMDP(passable, prims, goal_cells=goal_cells)
    demos = _demos(rng, mdp, 2, with_actions=True, n=3, max_len=4, drop=0.2)
    w = torch.from_numpy(rng.uniform(0.1, 1.0, size=len(demos)))
    r = torch.from_numpy(rng.normal(size=(2, mdp.n_actions, *mdp.state_shape)))
    for budget in (None, TINY_BUDGET):
        _check(mdp, r, demos, w, 6, memory_gb=budget)  # partition form
        _check(mdp, r, demos, w, 6, memory_gb=budget, method="log")


def test_finite_differences_float64():
    """The gradient against central differences of the loss itself (not only against autograd)."""
    rng = np.random.default_rng(0)
    mdp = GridMDP(torch.from_numpy(random_grid(rng, 4, 4)[0]), 8)
    demos = _demos(rng, mdp, 1, with_actions=False, n=3, max_len=5)
    w = torch.ones(len(demos), dtype=torch.float64)
    r = torch.from_numpy(rng.normal(size=(1, 4, 4))).requires_grad_(True)
    loss = finite_nll(mdp, r, demos, w, horizon=6)
    (g,) = torch.autograd.grad(loss, r)
    eps = 1e-6
    for idx in [(0, i, j) for i in range(4) for j in range(4) if bool(mdp.state_mask[0, i, j])][:6]:
        rp, rm = r.detach().clone(), r.detach().clone()
        rp[idx] += eps
        rm[idx] -= eps
        fd = (
            float(finite_nll(mdp, rp, demos, w, horizon=6)) - float(finite_nll(mdp, rm, demos, w, horizon=6))
        ) / (2 * eps)
        assert abs(fd - float(g[idx])) < 1e-6


def test_float32_matches_float64_and_keeps_the_dtype():
    rng = np.random.default_rng(4)
    mdp = GridMDP(torch.from_numpy(random_grid(rng, 6, 6)[0]), 8)
    demos = _demos(rng, mdp, 1, with_actions=True, n=4, max_len=6)
    w = torch.ones(len(demos), dtype=torch.float64)
    r64 = torch.from_numpy(rng.normal(size=(1, 6, 6))).requires_grad_(True)
    (g64,) = torch.autograd.grad(finite_nll(mdp, r64, demos, w, horizon=8), r64)
    r32 = r64.detach().float().requires_grad_(True)
    loss = finite_nll(mdp, r32, demos, w.float(), horizon=8)
    (g32,) = torch.autograd.grad(loss, r32)
    assert loss.dtype == g32.dtype == torch.float32
    assert torch.allclose(g32.double(), g64, atol=1e-5)


def test_an_unreachable_goal_is_named():
    passable = torch.ones(1, 3, 5, dtype=torch.bool)
    passable[0, :, 2] = False  # a wall between the start and the goal
    goals = torch.zeros_like(passable)
    goals[0, 1, 4] = True
    mdp = GridMDP(passable, 8, goals=goals)
    demos = Trajectories.from_lists([[5, 6]])  # (1, 0) -> (1, 1), left of the wall
    with pytest.raises(UnreachableDemonstrationError, match="map 0"):
        finite_nll(
            mdp, torch.zeros(1, 3, 5, dtype=torch.float64), demos, torch.ones(1), horizon=6, reach_goal=True
        )


def test_the_held_out_likelihood_reads_only_recorded_values():
    """finite_log_likelihood (evaluation: no forward pass, no gradient, checkpoints allowed)
    equals demo_log_likelihood per demonstration."""
    from deep_irl.planning.likelihood import finite_log_likelihood

    rng = np.random.default_rng(8)
    mdp = GridMDP(torch.from_numpy(random_grid(rng, 5, 6)[0]), 8, invalid="stay", slip=0.2)
    demos = _demos(rng, mdp, 1, with_actions=True, n=5, max_len=6)
    r = torch.from_numpy(rng.normal(size=(1, 5, 6)))
    ref = demo_log_likelihood(mdp, r, demos, horizon=9)
    for budget in (None, TINY_BUDGET):
        ll = finite_log_likelihood(mdp, r, demos, horizon=9, memory_gb=budget)
        assert torch.allclose(ll, ref, atol=1e-10)


def test_the_map_expert_on_a_small_map_of_its_own(tmp_path):
    """deep_irl.data.worlds.map_expert on a small ROS map: three copies of the map, expert paths
    that are least-cost under the documented cost, features in their documented order."""
    from PIL import Image

    from deep_irl.data.worlds.map_expert import FEATURE_NAMES, expert_cost, map_expert_dataset
    from deep_irl.io.ros_map import load_ros_map
    from deep_irl.planning import path_cost

    img = np.full((40, 50), 254, np.uint8)
    img[10:30, 20:23] = 0  # a shelf
    Image.fromarray(img).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    ds = map_expert_dataset(load_ros_map(tmp_path / "m.yaml"), (2, 1, 1), seed=1, min_m=0.5, max_m=1.5)
    assert ds.n_maps == 3 and len(ds) == 4 and ds.feature_names == FEATURE_NAMES
    cost = expert_cost(ds.features[0])
    for p in ds.trajectories:
        best = least_cost_path(ds.passable[0], cost, tuple(p[0]), tuple(p[-1]))
        assert abs(path_cost(cost, p) - path_cost(cost, best)) < 1e-9
    assert np.allclose(ds.true_reward[0][ds.passable[0]], -cost[ds.passable[0]])
    win = map_expert_dataset(
        load_ros_map(tmp_path / "m.yaml"), (2, 1, 1), seed=1, min_m=0.5, max_m=1.5, margin=3
    )
    assert win.n_maps == len(win) == 4 and win.map_group.tolist() == [0, 0, 1, 2]
    for j, p in enumerate(win.trajectories):
        assert win.goals[j][tuple(p[-1])] and win.goals[j].sum() == 1  # its own goal, at its end
