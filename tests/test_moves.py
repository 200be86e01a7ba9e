"""The move rule (deep_irl.mdp.moves) against the dense oracle's independent copy, in numpy and
torch, and its users: dataset validation errors, least-cost paths."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from deep_irl.mdp import GridMDP
from deep_irl.mdp.moves import (
    corner_free,
    move_index,
    move_indices,
    moves_for,
    steps_valid,
    valid_moves,
)
from deep_irl.planning.search import grid_graph
from deep_irl.testing import dense_grid, random_grid
from deep_irl.testing.dense import grid_moves


@given(st.integers(0, 2**31 - 1), st.sampled_from([4, 8]))
def test_valid_moves_match_the_dense_oracle_in_numpy_and_torch(seed, connectivity):
    rng = np.random.default_rng(seed)
    passable, _ = random_grid(rng, 5, 6)
    assert list(moves_for(connectivity)) == grid_moves(connectivity)
    ref = dense_grid(passable, connectivity).available.T.reshape(-1, 5, 6)  # mask mode: = valid
    np_valid = valid_moves(passable, moves_for(connectivity))
    t_valid = valid_moves(torch.from_numpy(passable)[None], moves_for(connectivity))[0]
    assert np.array_equal(np_valid, ref) and np.array_equal(t_valid.numpy(), ref)
    assert torch.equal(GridMDP(torch.from_numpy(passable), connectivity).valid[0], t_valid)
    # steps_valid agrees with the table for every (cell, move) whose target is on the map.
    moves = moves_for(connectivity)
    rr, cc = np.nonzero(passable)
    for a, (dr, dc) in enumerate(moves):
        tr, tc = rr + dr, cc + dc
        on = (tr >= 0) & (tr < 5) & (tc >= 0) & (tc < 6)
        on[on] = passable[tr[on], tc[on]]
        src = np.stack([rr[on], cc[on]], 1)
        ok = steps_valid(passable, src, src + [dr, dc], connectivity)
        assert np.array_equal(ok, np_valid[a, rr[on], cc[on]])
        assert all(corner_free(passable, r, c, dr, dc) == k for (r, c), k in zip(src, ok, strict=True))
    # The least-cost graph has exactly the valid non-stay moves as edges.
    assert grid_graph(passable, np.ones(passable.shape), connectivity).nnz == int(np_valid[1:].sum())


def test_move_index():
    assert move_index(0, 0) == 0 and move_index(1, 1, 8) == 6
    with pytest.raises(ValueError, match="not a move"):
        move_index(1, 1, 4)
    assert move_indices(np.array([[0, 1], [2, 0], [-1, -1]]), 8).tolist() == [2, -1, 8]
    with pytest.raises(ValueError, match="connectivity"):
        moves_for(6)
