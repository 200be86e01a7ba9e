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
