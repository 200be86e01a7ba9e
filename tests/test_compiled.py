"""The fused step kernels through torch.compile (deep_irl.planning.compiled): the same plan and
gradient as eager (float32 to 1e-5 relative, float64 to 1e-9), one compilation for every map
size, and the ``compile`` setting's rules (True / False / "auto")."""

import numpy as np
import pytest
import torch
from scipy import ndimage

from deep_irl.mdp import GridMDP
from deep_irl.planning import compiled as ck
from deep_irl.planning import expected_visitation, maxent_loss, soft_value_iteration
from deep_irl.planning.spec import PlannerSpec, PlannerSpecError
from deep_irl.testing import random_grid


def _problem(seed: int, h: int, w: int, batch: int, dtype, goals: bool = False):
    """``batch`` random maps, a start in each; with ``goals`` a goal cell in the start's
    8-connected component (the last one of it in row-major order)."""
    rng = np.random.default_rng(seed)
    masks = [random_grid(rng, h, w, wall_prob=0.15)[0] for _ in range(batch)]
    start = torch.zeros(batch, h, w, dtype=dtype)
    goal = torch.zeros(batch, h, w, dtype=torch.bool)
    for b, m in enumerate(masks):
        parts, _ = ndimage.label(m, structure=np.ones((3, 3)))
        r, c = np.argwhere(m)[0]
        start[b, r, c] = 1.0
        gr, gc = np.argwhere(parts == parts[r, c])[-1]
        goal[b, gr, gc] = (gr, gc) != (r, c)
    passable = torch.from_numpy(np.stack(masks))
    mdp = GridMDP(passable, 8, goals=goal if goals else None)
    reward = -(0.1 + torch.from_numpy(rng.random((batch, h, w)))).to(dtype)
    return mdp, reward, start


def _run(mdp, reward, start, horizon, compile_, reach_goal=False):
    plan = soft_value_iteration(mdp, reward, horizon=horizon, compile=compile_, reach_goal=reach_goal)
    d = expected_visitation(plan, start)
    r = reward.clone().requires_grad_(True)
    loss = maxent_loss(
        mdp, r, start * horizon, start, horizon=horizon, compile=compile_, reach_goal=reach_goal
    )
    loss.backward()
    return plan, d, r.grad


def _rel(a, b) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-30))


@pytest.mark.parametrize(
    "goals, reach_goal, dtypes",
    [
        (False, False, (torch.float32,)),  # the fused partition kernels
        (True, False, (torch.float32,)),  # their variant with terminal cells
        (True, True, (torch.float32,)),  # reach_goal: log space's kernels (graph breaks allowed)
    ],
)
def test_compiled_matches_eager(goals, reach_goal, dtypes):
    """Values, visitations and the MaxEnt gradient, compiled against eager (float32 to 1e-5
    relative, float64 to 1e-9); then a map of another size: no new graph (dynamic shapes)."""
    from torch._dynamo.utils import counters

    tols = {torch.float32: 1e-5, torch.float64: 1e-9}
    for dtype in dtypes:
        mdp, reward, start = _problem(3, 9, 11, batch=3, dtype=dtype, goals=goals)
        eager = _run(mdp, reward, start, 24, False, reach_goal=reach_goal)
        comp = _run(mdp, reward, start, 24, True, reach_goal=reach_goal)
        assert comp[0].method == eager[0].method == ("log" if reach_goal else "partition")
        live = mdp.state_mask
        assert _rel(comp[0].state_values(0)[live], eager[0].state_values(0)[live]) < tols[dtype]
        assert _rel(comp[1], eager[1]) < tols[dtype]
        assert _rel(comp[2], eager[2]) < tols[dtype]
    before = counters["stats"]["unique_graphs"]
    mdp, reward, start = _problem(5, 14, 7, batch=3, dtype=dtypes[-1], goals=goals)
    eager = _run(mdp, reward, start, 24, False, reach_goal=reach_goal)
    comp = _run(mdp, reward, start, 24, True, reach_goal=reach_goal)
    assert _rel(comp[1], eager[1]) < tols[dtypes[-1]]
    if not reach_goal:  # log space's kernels specialise on sizes (their views read offsets)
        assert counters["stats"]["unique_graphs"] == before


def _grid_run(mdp, reward, start, horizon, compile_, memory_gb):
    plan = soft_value_iteration(mdp, reward, horizon=horizon, compile=compile_, memory_gb=memory_gb)
    d = expected_visitation(plan, start)
    r = reward.clone().requires_grad_(True)
    maxent_loss(
        mdp, r, d.detach() * 0.7, start, horizon=horizon, compile=compile_, memory_gb=memory_gb
    ).backward()
    return plan, d, r.grad


@pytest.mark.filterwarnings("ignore::deep_irl.planning.checkpoints.MemoryBudgetWarning")
def test_grouped_steps_match_eager_with_checkpoints_and_the_likelihood(monkeypatch):
    """The compiled grid planner runs a block's plain steps GROUP to a call (grid_kernels.GROUP);
    against eager (float32, 1e-5 relative): with every slice kept and with checkpoints (the
    ring of slices and recomputed segments), and the likelihood's NLL and gradient (probes in the
    backward pass, start mass entering at every step of the forward pass)."""
    from deep_irl.planning import Trajectories
    from deep_irl.planning import grid_kernels as gk
    from deep_irl.planning.grid_kernels import GROUP
    from deep_irl.planning.likelihood import finite_nll

    calls = {"back_steps": 0, "fwd_steps": 0}

    def counting(name):
        inner = getattr(gk.GridSteps, name)

        def counted(self, *a):
            calls[name] += 1
            return inner(self, *a)

        return counted

    for name in calls:
        monkeypatch.setattr(gk.GridSteps, name, counting(name))

    mdp, reward, start = _problem(7, 10, 12, batch=3, dtype=torch.float32, goals=False)
    T = 5 * GROUP + 6  # groups, single steps between them, a partial block at the end
    slice_gb = 3 * 12 * 14 * 4 / 2**30
    for memory_gb in (None, 12 * slice_gb):
        eager = _grid_run(mdp, reward, start, T, False, memory_gb)
        comp = _grid_run(mdp, reward, start, T, True, memory_gb)
        if memory_gb is not None:
            assert comp[0].z.stride is not None
        assert calls["back_steps"] >= 5 and calls["fwd_steps"] >= 4  # the groups ran
        calls.update(back_steps=0, fwd_steps=0)
        live = mdp.state_mask
        for t in (0, 9, T - 1):
            assert _rel(comp[0].state_values(t)[live], eager[0].state_values(t)[live]) < 1e-5
        for a, b in zip(comp[1:], eager[1:], strict=True):
            assert _rel(a, b) < 1e-5
    rng = np.random.default_rng(3)
    states, batch = [], []
    for b in range(3):
        cells = np.flatnonzero(mdp.state_mask[b].reshape(-1).numpy())
        for _ in range(4):  # paths of one cell staying put: a start at every length
            states.append([int(rng.choice(cells))] * int(rng.integers(2, T)))
            batch.append(b)
    demos = Trajectories.from_lists(states, batch=batch)
    w = torch.full((len(states),), 1.0 / len(states))
    out = []
    for compile_ in (False, True):
        r = reward.clone().requires_grad_(True)
        loss = finite_nll(mdp, r, demos, w, horizon=T, compile=compile_, memory_gb=12 * slice_gb)
        (g,) = torch.autograd.grad(loss, r)
        out.append((loss.detach(), g))
    assert abs(float(out[1][0] - out[0][0])) < 1e-5 * abs(float(out[0][0]))
    assert _rel(out[1][1], out[0][1]) < 1e-5


def test_auto_compiles_large_problems_only():
    assert ck.resolve("auto", ck.AUTO_MIN_CELLS - 1) is False
    assert ck.resolve("auto", ck.AUTO_MIN_CELLS) is True
    assert ck.resolve("auto", ck.AUTO_MIN_CELLS, fused=False) is False  # log space, tables
    assert ck.resolve(True, 1) is True and ck.resolve(False, 10**9) is False
    with pytest.raises(ValueError, match="True, False or 'auto'"):
        ck.resolve("yes", 1)


def test_planner_spec_compile_setting():
    assert PlannerSpec(compile="auto").compile == "auto"
    with pytest.raises(PlannerSpecError, match="true, false or auto"):
        PlannerSpec(compile="sometimes")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_compiled_on_cuda_matches_cpu_eager():
    mdp, reward, start = _problem(4, 16, 16, batch=2, dtype=torch.float32, goals=True)
    cpu = _run(mdp, reward, start, 32, False, reach_goal=True)
    gpu = _run(mdp.to("cuda"), reward.cuda(), start.cuda(), 32, True, reach_goal=True)
    for a, b in zip(gpu[1:], cpu[1:], strict=True):
        assert _rel(a.cpu(), b) < 1e-5


def _lattice_problem(seed: int, batch: int, dtype, stay: bool, size=(9, 10), radius: float = 1.0):
    """``batch`` random maps (9 x 10) on an 8-heading lattice (straight and turns of one heading), goal
    cells, a state-action reward, a start pose on a state of each map."""
    from deep_irl.mdp import StateLatticeMDP, generate_primitives

    rng = np.random.default_rng(seed)
    passable = rng.random((batch, *size)) > 0.12
    passable[:, 3:6, 3:7] = True
    goal_cells = torch.from_numpy((rng.random((batch, *size)) < 0.05) & passable)
    prims = generate_primitives(8, radius, 0.5, turns=(1,), reverse=False)
    mdp = StateLatticeMDP(torch.from_numpy(passable), prims, goal_cells=goal_cells, stay=stay)
    reward = -(0.1 + torch.from_numpy(rng.random((batch, mdp.n_actions, *mdp.state_shape)))).to(dtype)
    start = torch.zeros(batch, *mdp.state_shape, dtype=dtype)
    for b in range(batch):
        live = (mdp.state_mask[b] & ~mdp.terminal[b]).nonzero()
        start[(b, *live[len(live) // 2].tolist())] = 1.0
    return mdp, reward, start


def _lattice_run(mdp, reward, start, horizon, compile_, memory_gb=None):
    plan = soft_value_iteration(mdp, reward, horizon=horizon, compile=compile_, memory_gb=memory_gb)
    d = expected_visitation(plan, start)
    sa = expected_visitation(plan, start, per_action=True)
    r = reward.clone().requires_grad_(True)
    expert = sa.detach() * 0.5
    loss = maxent_loss(mdp, r, expert, start, horizon=horizon, compile=compile_, memory_gb=memory_gb)
    loss.backward()
    return plan, d, sa, r.grad


@pytest.mark.filterwarnings("ignore:the planner needs")
@pytest.mark.parametrize("stay", [False, True])
def test_compiled_lattice_matches_eager(stay):
    """The lattice's fused kernels (deep_irl.planning.lattice_kernels), compiled against eager:
    values, state and per-action visitations and the MaxEnt gradient (float32 to 1e-5
    relative), with goal cells, blocks of offsets (T > 8) and a memory budget small enough to
    force checkpoints (the segments recomputed from them)."""
    mdp, reward, start = _lattice_problem(7, 3, torch.float32, stay)
    T = 21
    slice_gb = mdp.batch_size * mdp.n_headings * (9 + 2 * mdp.margin) * (10 + 2 * mdp.margin) * 4 / 2**30
    for memory_gb in (None, 6 * slice_gb):
        eager = _lattice_run(mdp, reward, start, T, False, memory_gb)
        comp = _lattice_run(mdp, reward, start, T, True, memory_gb)
        assert comp[0].method == eager[0].method == "partition"
        assert comp[0].compile is True and eager[0].compile is False
        if memory_gb is not None:
            assert comp[0].z.stride is not None  # checkpoints, not every slice
        live = mdp.state_mask
        for t in (0, 9, T - 1):
            assert _rel(comp[0].state_values(t)[live], eager[0].state_values(t)[live]) < 1e-5
        for a, b in zip(comp[1:], eager[1:], strict=True):
            assert _rel(a, b) < 1e-5
    if stay:
        return
    # Another map size and another primitive set (a wider turn: other offsets, as many moves per
    # heading): the same compiled kernels, no new graph (the geometry is dynamic).
    from torch._dynamo.utils import counters

    before = counters["stats"]["unique_graphs"]
    mdp, reward, start = _lattice_problem(9, 2, torch.float32, stay, size=(12, 8), radius=1.5)
    eager = _lattice_run(mdp, reward, start, T, False)
    comp = _lattice_run(mdp, reward, start, T, True)
    for a, b in zip(comp[1:], eager[1:], strict=True):
        assert _rel(a, b) < 1e-5
    assert counters["stats"]["unique_graphs"] == before


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
@pytest.mark.filterwarnings("ignore:the planner needs")
def test_compiled_lattice_on_cuda_matches_cpu_eager():
    """The lattice kernels compiled for CUDA (Triton) against eager on the CPU."""
    mdp, reward, start = _lattice_problem(7, 2, torch.float32, True)
    cpu = _lattice_run(mdp, reward, start, 21, False)
    gpu = _lattice_run(mdp.to("cuda"), reward.cuda(), start.cuda(), 21, True)
    for a, b in zip(gpu[1:], cpu[1:], strict=True):
        assert _rel(a.cpu(), b) < 1e-5


@pytest.mark.filterwarnings("ignore:the planner needs")
def test_lattice_kernels_run_eagerly_too():
    """The lattice's per-heading kernels uncompiled (what runs where compiling fails) give the
    compiled plan's visitations, its checkpointed segments recomputed by them."""
    mdp, reward, start = _lattice_problem(5, 2, torch.float32, True)
    slice_gb = mdp.batch_size * mdp.n_headings * (9 + 2 * mdp.margin) * (10 + 2 * mdp.margin) * 4 / 2**30
    plan = soft_value_iteration(mdp, reward, horizon=21, compile=True, memory_gb=6 * slice_gb)
    assert plan.z.stride is not None
    compiled = expected_visitation(plan, start, per_action=True)
    plan = soft_value_iteration(mdp, reward, horizon=21, compile=True, memory_gb=6 * slice_gb)
    R = plan.z.recursion
    R.steps = R.lattice_steps(False, False)
    assert not R.steps.compiled
    assert _rel(expected_visitation(plan, start, per_action=True), compiled) < 1e-5


def test_auto_keeps_small_lattices_eager():
    """Under "auto" a pose lattice compiles from AUTO_MIN_LATTICE_CELLS poses only; below, it keeps
    the MDP's own eager operators (not the fused layout)."""
    n = ck.AUTO_MIN_LATTICE_CELLS
    assert ck.resolve("auto", n - 1, min_cells=n) is False and ck.resolve("auto", n, min_cells=n) is True
    mdp, reward, _ = _lattice_problem(7, 1, torch.float32, False)
    plan = soft_value_iteration(mdp, reward, horizon=5)
    assert plan.compile is False and not plan.z.recursion.lattice


@pytest.mark.filterwarnings("ignore:the planner needs")
def test_lattice_layout_matches_dense_reference_float64():
    """The lattice's compiled kernels on their flat padded layout in float64 against log space, to
    1e-9 (the dense-reference tests cover log space and the partition form further)."""
    mdp, reward, start = _lattice_problem(8, 2, torch.float64, True)
    part = soft_value_iteration(mdp, reward, horizon=19, memory_gb=1e-4, compile=True)
    log = soft_value_iteration(mdp, reward, horizon=19, method="log")
    assert part.method == "partition" and part.z.stride is not None
    live = mdp.state_mask
    assert _rel(part.state_values(0)[live], log.state_values(0)[live]) < 1e-9
    assert part.compile is True and part.z.recursion.lattice  # the fused layout, compiled
    sa_p = expected_visitation(part, start, per_action=True)
    sa_l = expected_visitation(log, start, per_action=True)
    assert _rel(sa_p, sa_l) < 1e-9
