"""Planner memory sublinear in the horizon: a plan that keeps only checkpoints (a memory budget)
gives the stored recursion's values, visitations and objectives (float64: 1e-9; float32: to
float32 rounding), for the partition form and log space on grids, TTC-like tables and pose
lattices, with goals, slip and reach_goal; and the stride follows the budget."""

import numpy as np
import pytest
import torch

from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP, generate_primitives
from deep_irl.planning import Starts, greedy_paths, maxent_loss, soft_value_iteration, value_iteration
from deep_irl.planning.checkpoints import GIB, MemoryBudgetWarning, checkpoint_stride, segments
from deep_irl.planning.starts import Probes
from deep_irl.testing import random_grid, random_lattice

pytestmark = pytest.mark.filterwarnings("ignore::deep_irl.planning.checkpoints.MemoryBudgetWarning")
TINY = 1e-9  # GiB: checkpoints on every problem below


def _grid(rng, goals=False, slip=0.0, B=3, H=6, W=7):
    masks = [random_grid(rng, H, W, goal_prob=0.1 if goals else 0.0) for _ in range(B)]
    passable = torch.from_numpy(np.stack([m[0] for m in masks]))
    g = torch.from_numpy(np.stack([m[1] for m in masks])) if goals else None
    return GridMDP(passable, 8, invalid="stay" if slip else "mask", slip=slip, goals=g)


def _table(rng):
    lat = random_lattice(rng, n_states=11, n_actions=3, terminal_prob=0.15)
    as_t = lambda k: None if lat[k] is None else torch.from_numpy(lat[k])  # noqa: E731
    return TabularMDP(as_t("next_state"), None, as_t("available"), as_t("terminal"), batch_size=2)


def _poses(rng):
    prims = generate_primitives(8, 1.0, 0.5, turns=(1,))
    passable = torch.ones(2, 6, 6, dtype=torch.bool)
    passable[0, 3, 1:4] = False
    passable[1, 1:4, 3] = False
    goal_cells = torch.zeros_like(passable)
    goal_cells[:, 5, 5] = True
    return StateLatticeMDP(passable, prims, goal_cells=goal_cells)


def _starts(rng, mdp, T, n=12):
    live = (mdp.state_mask & ~mdp.terminal).reshape(mdp.batch_size, -1)
    b, s = live.nonzero(as_tuple=True)
    pick = torch.from_numpy(rng.choice(len(b), size=n))
    w = torch.from_numpy(rng.uniform(0.2, 1.0, size=n))
    return Starts(b[pick], s[pick], w, torch.from_numpy(rng.integers(0, T, size=n)))


CASES = [
    ("grid", "partition", dict()),
    ("grid goals", "partition", dict(goals=True)),
    ("grid goals", "log reach_goal", dict(goals=True)),
    ("grid slip", "log", dict(slip=0.2)),
    ("table", "partition", dict()),
    ("table sa", "partition", dict()),
    ("poses sa", "partition", dict()),
    ("poses sa", "log", dict()),
]


@pytest.mark.parametrize("kind,method,kw", CASES)
@pytest.mark.parametrize("T", [5, 23, 40])
def test_checkpointed_plans_equal_the_stored_recursion(kind, method, kw, T):
    rng = np.random.default_rng(hash((kind, method, T)) % 2**32)
    mdp = (
        _grid(rng, **kw)
        if kind.startswith("grid")
        else _table(rng)
        if kind.startswith("table")
        else _poses(rng)
    )
    A, B = mdp.n_actions, mdp.batch_size
    sa = kind.endswith("sa")
    reward = torch.from_numpy(
        rng.normal(scale=0.5, size=(B, A, *mdp.state_shape) if sa else (B, *mdp.state_shape))
    )
    reach = method.endswith("reach_goal")
    opts = dict(horizon=T, method="log" if method.startswith("log") else "partition", reach_goal=reach)
    if reach:
        reward = -reward.abs()
    stored = soft_value_iteration(mdp, reward, **opts)
    kept = soft_value_iteration(mdp, reward, memory_gb=TINY, **opts)
    for t in range(T + 1):
        a, b = stored.state_values(t), kept.state_values(t)
        assert torch.equal(torch.isfinite(a), torch.isfinite(b))
        fin = torch.isfinite(a)
        assert torch.allclose(a[fin], b[fin], atol=1e-9, rtol=1e-9), (t, float((a[fin] - b[fin]).abs().max()))
    starts = _starts(rng, mdp, T)
    if reach:  # starts that can reach a goal in time
        ok = torch.isfinite(stored.values.reshape(T + 1, B, -1)[starts.time, starts.batch, starts.state])
        starts = Starts(starts.batch[ok], starts.state[ok], starts.weight[ok], starts.time[ok])
    for per_action in (False, True) if mdp.n_actions and kind != "grid goals" else (False,):
        if per_action and opts["method"] == "partition" and kind.startswith("grid"):
            continue  # grid partition plans take state rewards only
        d1 = stored.visitation(starts, per_action=per_action)
        d2 = kept.visitation(starts, per_action=per_action)
        assert torch.allclose(d1, d2, atol=1e-9), float((d1 - d2).abs().max())
    # probes record V_t exactly, whatever is kept
    probes = Probes(starts.batch, starts.state, starts.time)
    probed = soft_value_iteration(mdp, reward, memory_gb=TINY, probes=probes, **opts).probed
    ref = stored.values.reshape(T + 1, B, -1)[starts.time, starts.batch, starts.state]
    assert torch.allclose(probed, ref.double(), atol=1e-9)


def test_the_maxent_loss_and_its_gradient_with_a_budget_float32():
    rng = np.random.default_rng(0)
    mdp = _grid(rng, goals=True, B=4, H=12, W=13)
    reward = torch.from_numpy(rng.normal(scale=0.3, size=(4, 12, 13))).float()
    starts = _starts(rng, mdp, 60, n=20)
    expert = torch.rand(4, 12, 13)
    out = []
    for budget in (None, TINY):
        r = reward.clone().requires_grad_(True)
        loss = maxent_loss(mdp, r, expert, starts, horizon=60, memory_gb=budget)
        (g,) = torch.autograd.grad(loss, r)
        out.append((float(loss.detach()), g))
    assert abs(out[0][0] - out[1][0]) <= 1e-5 * abs(out[0][0])
    assert torch.allclose(out[0][1], out[1][1], atol=1e-5, rtol=1e-4)


def test_a_float32_partition_plan_with_checkpoints_agrees_to_rounding():
    rng = np.random.default_rng(1)
    mdp = _grid(rng, B=2, H=20, W=20)
    reward = torch.from_numpy(rng.normal(scale=0.5, size=(2, 20, 20))).float()
    a = soft_value_iteration(mdp, reward, horizon=100, method="partition")
    b = soft_value_iteration(mdp, reward, horizon=100, method="partition", memory_gb=TINY)
    assert b.z.stride is not None and a.z.stride is None
    for t in (0, 37, 99):
        assert torch.allclose(a.state_values(t), b.state_values(t), rtol=1e-5, atol=1e-4)
    starts = _starts(rng, mdp, 100, n=10)
    d1, d2 = a.visitation(starts), b.visitation(starts)
    assert torch.allclose(d1, d2, rtol=1e-4, atol=1e-6)


def test_the_stride_follows_the_budget():
    step, ckpt = 1e6, 3e6
    assert checkpoint_stride(100, step, ckpt, None) is None  # no budget: keep all
    assert checkpoint_stride(100, step, ckpt, 1.0) is None  # 101 MB fit in 1 GiB
    k = checkpoint_stride(2048, step, ckpt, 1.0, multiple=8)
    assert k % 8 == 0 and abs(k - (2048 * 3) ** 0.5) <= 8
    need = 2048 / k * ckpt + (k + 1) * step
    assert need < 1.0 * GIB < 2049 * step  # the checkpoints fit where the stored recursion did not
    spans = segments(2048, k)
    assert spans[0][0] == 0 and spans[-1][1] == 2048
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))


def _stored_rollouts(mdp, reward, batch, starts, steps):
    """The reference: the stored plan of value_iteration, rolled out step by step."""
    B, S = mdp.batch_size, mdp.n_states
    T = int(steps.max())
    plan = value_iteration(mdp, reward, horizon=T, reach_goal=True)
    greedy, values = plan.greedy.reshape(T, B, S), plan.values.reshape(T + 1, B, S)
    term = mdp.terminal.reshape(B, S)
    out, reached = [], []
    for i in range(len(starts)):
        b, s, t = int(batch[i]), int(starts[i]), T - int(steps[i])
        ok = bool(torch.isfinite(values[t, b, s]))
        path = [s]
        while ok and not bool(term[b, s]) and t < T:
            a = int(greedy[t, b, s])
            s = int(mdp.successors_at(torch.tensor([b]), torch.tensor([s]))[0][0, a, 0])
            path.append(s)
            t += 1
        out.append(path)
        reached.append(ok and bool(term[b, s]))
    return out, reached


@pytest.mark.filterwarnings("ignore", category=MemoryBudgetWarning)  # the tiny budget
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("memory_gb", [None, 1e-7])
def test_greedy_paths_match_the_stored_plan(seed, memory_gb):
    # Checkpoints every few steps (a budget of ~100 bytes) or one segment: the same rollouts as
    # reading the whole stored plan, for walkers entering the plan at different steps.
    g = torch.Generator().manual_seed(seed)
    B, H, W = 2, 7, 8
    passable = torch.rand(B, H, W, generator=g) > 0.2
    goals = torch.zeros(B, H, W, dtype=torch.bool)
    goals[:, H - 1, W - 1] = passable[:, H - 1, W - 1] = True
    mdp = GridMDP(passable, 8, goals=goals)
    reward = -torch.rand(B, H, W, generator=g, dtype=torch.float64) * 3 - 0.1
    free = [torch.nonzero(passable[b].flatten()).flatten() for b in range(B)]
    batch = torch.tensor([0, 0, 1, 1, 1, 0])
    starts = torch.stack(
        [free[int(b)][torch.randint(len(free[int(b)]), (1,), generator=g)][0] for b in batch]
    )
    steps = torch.tensor([2, 5, 9, 13, 17, 20])
    positions, reached = greedy_paths(mdp, reward, batch, starts, steps, reach_goal=True, memory_gb=memory_gb)
    want, want_reached = _stored_rollouts(mdp, reward, batch, starts, steps)
    T = int(steps.max())
    if memory_gb is not None:
        assert len(segments(T, checkpoint_stride(T, B * H * W, 8.0 * B * H * W, memory_gb))) > 1
    assert reached.tolist() == want_reached
    for i, path in enumerate(want):
        got = positions[i, T - int(steps[i]) :].tolist()
        assert got[: len(path)] == path and set(got[len(path) :]) <= {path[-1]}


@pytest.mark.parametrize("goals", [False, True])
def test_kept_block_weights_give_the_renewed_forward_pass(goals):
    """The stored recursion keeps every block's edge weights where they fit the budget beside the
    slices; the forward pass then reads them instead of renewing them back: the same visitations
    (float64 1e-9), and the weights are dropped (renewed) when only the slices fit."""
    from deep_irl.planning import partition as pt

    rng = np.random.default_rng(7 + goals)
    mdp = _grid(rng, goals=goals, B=3, H=9, W=10)
    T = 4 * pt.BLOCK + 5
    reward = torch.from_numpy(rng.normal(scale=0.5, size=(3, 9, 10)))
    R = pt._Recursion(mdp, reward, T, False)
    slices = (T + 1) * pt._step_bytes(R)
    weights = R.base.numel() * R.base.element_size()
    only_slices = (slices + weights) / GIB  # the slices fit, every block's weights do not
    kept = soft_value_iteration(mdp, reward, horizon=T, method="partition")
    renewed = soft_value_iteration(mdp, reward, horizon=T, method="partition", memory_gb=only_slices)
    assert kept.z.stride is None and renewed.z.stride is None
    assert renewed.z.block_weights is None
    blocks = set(kept.z.block_of_step)
    assert len(blocks) == 1 + (T - 2) // pt.BLOCK and set(kept.z.block_weights) == blocks
    for t in range(T + 1):
        assert torch.allclose(kept.state_values(t), renewed.state_values(t), atol=1e-12)
    starts = _starts(rng, mdp, T)
    d1, d2 = kept.visitation(starts), renewed.visitation(starts)
    assert torch.allclose(d1, d2, atol=1e-9, rtol=1e-9), float((d1 - d2).abs().max())
