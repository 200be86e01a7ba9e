"""The planner's pooled scratch buffers (deep_irl.planning.workspace): memory reached from anywhere
is never handed out twice, freed buffers are reused, the limit holds, and plans stay exact."""

from __future__ import annotations

import pytest
import torch

from deep_irl.mdp import GridMDP
from deep_irl.planning import expected_visitation, soft_value_iteration
from deep_irl.planning import workspace as ws


@pytest.fixture(autouse=True)
def fresh_pool():
    ws.clear()
    yield
    ws.clear()
    ws.set_limit(ws._default_limit())


def test_a_freed_buffer_is_reused_and_a_held_one_is_not():
    a = ws.empty((4, 5), torch.float32, "cpu")
    assert a._base is None and a.is_contiguous() and a.shape == (4, 5)
    ptr = a.data_ptr()
    b = ws.empty((4, 5), torch.float32, "cpu")
    assert b.data_ptr() != ptr  # a is alive
    del a
    c = ws.empty((4, 5), torch.float32, "cpu")
    assert c.data_ptr() == ptr  # a's buffer, free again
    kept = c[1:, 2]  # a caller keeps a view of it: the buffer stays in use
    del c
    d = ws.empty((4, 5), torch.float32, "cpu")
    assert d.data_ptr() != ptr
    d.fill_(7.0)
    assert not torch.any(kept == 7.0) or kept.data_ptr() != d.data_ptr()
    assert ws.pooled_bytes()[0] == 3 * 20 * 4  # b, the buffer under kept, d


def test_long_lived_buffers_do_not_hide_the_free_ones():
    """A checkpointed plan keeps a few buffers for the whole plan (its checkpoints) while it
    recomputes segments beside them in buffers of the same size: the segments' buffers must be
    reused, not the pool grown by one buffer per request (which made it grow to its limit)."""
    kept = [ws.empty((8, 8), torch.float32, "cpu") for _ in range(40)]  # long-lived, in front
    for _ in range(50):  # segment after segment, each freed before the next
        seg = [ws.empty((8, 8), torch.float32, "cpu") for _ in range(3)]
        del seg
    used, free = ws.pooled_bytes()
    assert used == len(kept) * 64 * 4
    assert free == 3 * 64 * 4  # the first segment's three buffers, reused by every later one


def test_offsets_dtypes_and_sizes():
    x = ws.empty((3, 4), torch.float64, "cpu", offset=16)
    assert x.storage_offset() == 16 and x.dtype == torch.float64 and x._base is None
    del x
    y = ws.empty((3, 4), torch.float32, "cpu", offset=16)  # another dtype: not the float64 buffer
    assert y.dtype == torch.float32
    z = ws.zeros((2, 3), torch.float32, "cpu")
    assert torch.equal(z, torch.zeros(2, 3))
    big = ws.empty((100,), torch.float32, "cpu")
    p = big.data_ptr()
    del big
    assert ws.empty((60,), torch.float32, "cpu").data_ptr() == p  # at most twice the size: reused
    assert ws.empty((10,), torch.float32, "cpu").data_ptr() != p  # ten times: not held by a small one


def test_the_limit_drops_free_buffers_and_bounds_the_pool():
    ws.set_limit(1000)
    a = ws.empty((100,), torch.float32, "cpu")  # 400 bytes
    b = ws.empty((100,), torch.float32, "cpu")
    c = ws.empty((100,), torch.float32, "cpu")  # over the limit with a and b in use: not pooled
    assert sum(ws.pooled_bytes()) == 800
    del a, b, c
    assert ws.pooled_bytes() == (0, 800)
    ws.set_limit(400)
    assert ws.pooled_bytes() == (0, 400)
    ws.set_limit(0)
    assert ws.pooled_bytes() == (0, 0)


def test_inference_mode_and_other_devices_are_not_pooled():
    with torch.inference_mode():
        x = ws.empty((8,), torch.float32, "cpu")
    assert x.is_inference()
    assert ws.pooled_bytes() == (0, 0)
    if torch.cuda.is_available():
        y = ws.empty((8,), torch.float32, "cuda")
        assert y.is_cuda and ws.pooled_bytes() == (0, 0)


def test_plans_on_reused_buffers_are_exact():
    """Plan after plan on the pooled buffers (whatever an earlier plan left in them): the same
    values and visitations as the first, bit for bit, including a plan still alive beside."""
    torch.manual_seed(0)
    passable = torch.rand(3, 9, 11) > 0.15
    passable[:, 4, 5] = True
    reward = -0.2 - torch.rand(3, 9, 11)
    start = torch.zeros(3, 9, 11)
    start[:, 4, 5] = 1.0
    mdp = GridMDP(passable, 8, invalid="stay")

    def run(r):
        plan = soft_value_iteration(mdp, r, horizon=20, method="partition")
        return plan, plan.state_values(0), expected_visitation(plan, start)

    keep, v0, d0 = run(reward)
    assert ws.pooled_bytes()[0] > 0  # the plan holds pooled slices
    _, v1, d1 = run(reward * 3.0)  # other numbers in the buffers
    del _
    for _ in range(2):
        p, v, d = run(reward)
        assert torch.equal(v, v0) and torch.equal(d, d0)
        del p
    assert torch.equal(keep.state_values(0), v0)  # the first plan's slices were never handed out
    assert not torch.equal(v1, v0)
