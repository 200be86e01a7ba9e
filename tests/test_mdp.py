"""GridMDP and TabularMDP: the move rules on hand-checked maps, operator adjointness, errors."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from deep_irl.mdp import MOVES_4, MOVES_8, GridMDP, TabularMDP, pad_maps
from deep_irl.testing import dense_grid, dense_tabular, lattice_mdp, random_grid, random_lattice


def test_moves_are_documented_and_stay_first():
    assert GridMDP(torch.ones(2, 2, dtype=torch.bool), 4).moves == list(MOVES_4)
    m8 = GridMDP(torch.ones(2, 2, dtype=torch.bool), 8)
    assert m8.moves == list(MOVES_8) and m8.moves[0] == (0, 0) and m8.n_actions == 9
    assert set(m8.moves[1:5]) == {(-1, 0), (0, 1), (1, 0), (0, -1)}


def test_corner_cutting_is_forbidden():
    # . # .
    # . . .
    passable = torch.tensor([[1, 0, 1], [1, 1, 1]], dtype=torch.bool)
    mdp = GridMDP(passable, 8)
    a = {m: i for i, m in enumerate(mdp.moves)}
    v = mdp.valid[0]
    assert not v[a[(-1, 1)], 1, 0]  # (1,0) -> (0,1) is a wall anyway
    assert not v[a[(1, 1)], 0, 0]  # (0,0) -> (1,1): orthogonal (0,1) is a wall
    assert not v[a[(-1, -1)], 1, 2]  # (1,2) -> (0,1): target is a wall
    assert not v[a[(1, -1)], 0, 2]  # (0,2) -> (1,1): orthogonal (0,1) is a wall
    assert v[a[(1, 0)], 0, 0] and v[a[(0, 1)], 1, 0] and v[a[(0, 0)], 0, 0]
    assert not v[:, 0, 1].any()  # no action from a wall
    assert not v[a[(-1, 0)], 0, 0]  # off the map


def test_invalid_modes_and_availability():
    passable = torch.tensor([[1, 0], [1, 1]], dtype=torch.bool)
    masked = GridMDP(passable, 4, invalid="mask")
    stay = GridMDP(passable, 4, invalid="stay")
    assert torch.equal(masked.available, masked.valid)
    assert stay.available[0, :, 0, 0].all() and not stay.available[0, :, 0, 1].any()
    # (0,0) in stay mode: up/left/right invalid -> they keep the agent at (0,0).
    nxt, prob = stay.successors_at(torch.tensor([0]), torch.tensor([0]))
    assert nxt[0, :, 0].tolist() == [0, 0, 0, 2, 0]
    assert prob[0, :, 0].tolist() == [1.0] * 5


def test_grid_errors_are_clear():
    with pytest.raises(TypeError, match="bool"):
        GridMDP(torch.ones(2, 2), 8)
    with pytest.raises(ValueError, match="connectivity"):
        GridMDP(torch.ones(2, 2, dtype=torch.bool), 6)
    with pytest.raises(ValueError, match="slip"):
        GridMDP(torch.ones(2, 2, dtype=torch.bool), 8, slip=1.0)
    with pytest.raises(ValueError, match="invalid"):
        GridMDP(torch.ones(2, 2, dtype=torch.bool), 8, invalid="wrap")
    with pytest.raises(ValueError, match="impassable"):
        GridMDP(torch.tensor([[True, False]]), 8, goals=torch.tensor([[False, True]]))


def test_pad_maps_pads_with_walls():
    a = torch.ones(2, 3, dtype=torch.bool)
    b = torch.ones(4, 2, dtype=torch.bool)
    p = pad_maps([a, b])
    assert p.shape == (2, 4, 3) and p[0, 2:].sum() == 0 and p[1, :, 2].sum() == 0
    f = pad_maps([torch.ones(2, 2, 3), torch.ones(2, 1, 1)], value=0.0)
    assert f.shape == (2, 2, 2, 3) and float(f[1].sum()) == 2.0


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("invalid", ["mask", "stay"])
@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_grid_operators_match_dense_transition_matrix(connectivity, invalid, slip):
    rng = np.random.default_rng(connectivity * 10 + int(slip * 10) + len(invalid))
    passable, _ = random_grid(rng, 4, 5)
    mdp = GridMDP(torch.from_numpy(passable), connectivity, invalid, slip)
    dense = dense_grid(passable, connectivity, invalid, slip)
    v = rng.normal(size=20)
    ev = mdp.expect(torch.from_numpy(v).view(1, 4, 5))[0].reshape(mdp.n_actions, -1).numpy().T
    ref = np.einsum("sap,p->sa", dense.P, v) * dense.available
    assert np.allclose(ev, ref, atol=1e-12)
    mass = rng.random((mdp.n_actions, 20)) * dense.available.T
    pushed = mdp.push(torch.from_numpy(mass).view(1, -1, 4, 5))[0].reshape(-1).numpy()
    assert np.allclose(pushed, np.einsum("as,sap->p", mass, dense.P), atol=1e-12)
    # successors_at lists the same distribution, one cell at a time.
    cells = torch.from_numpy(np.flatnonzero(passable))
    nxt, prob = mdp.successors_at(torch.zeros_like(cells), cells)
    P = np.zeros((len(cells), mdp.n_actions, 20))
    for k in range(nxt.shape[-1]):
        np.add.at(
            P,
            (np.arange(len(cells))[:, None], np.arange(mdp.n_actions)[None], nxt[..., k].numpy()),
            prob[..., k].numpy(),
        )
    assert np.allclose(P, dense.P[cells.numpy()], atol=1e-12)


@given(
    st.integers(0, 10_000),
    st.sampled_from([4, 8]),
    st.sampled_from(["mask", "stay"]),
    st.sampled_from([0.0, 0.2]),
)
def test_push_is_the_adjoint_of_expect(seed, connectivity, invalid, slip):
    rng = np.random.default_rng(seed)
    passable, _ = random_grid(rng, 3, 4)
    mdp = GridMDP(torch.from_numpy(passable), connectivity, invalid, slip)
    v = torch.from_numpy(rng.normal(size=(1, 3, 4)))
    m = torch.from_numpy(rng.random((1, mdp.n_actions, 3, 4))) * mdp.available
    assert torch.allclose((mdp.push(m) * v).sum(), (m * mdp.expect(v)).sum(), atol=1e-12)


def test_tabular_operators_match_dense():
    rng = np.random.default_rng(3)
    for outcomes in (1, 3):
        lat = random_lattice(rng, n_outcomes=outcomes)
        mdp = lattice_mdp(lat)
        dense = dense_tabular(**lat)
        v = rng.normal(size=7)
        live = dense.available & ~dense.terminal[:, None]
        ev = mdp.expect(torch.from_numpy(v)[None])[0].numpy().T
        assert np.allclose(ev * live, np.einsum("sap,p->sa", dense.P, v), atol=1e-12)
        mass = rng.random((3, 7)) * live.T
        pushed = mdp.push(torch.from_numpy(mass)[None])[0].numpy()
        assert np.allclose(pushed, np.einsum("as,sap->p", mass, dense.P), atol=1e-12)


def test_tabular_fused_operators_match_their_definitions():
    """The partition form's fused operators (expect_sum, push_weighted, accumulate_successor,
    scale_by_successor) against expect / push, with weights 0 where an action is unavailable (as
    the planner's are), on deterministic and stochastic tables."""
    rng = np.random.default_rng(5)
    for outcomes in (1, 3):
        lat = random_lattice(rng, n_states=9, n_actions=4, n_outcomes=outcomes)
        mdp = lattice_mdp(lat, batch_size=2)
        v = torch.from_numpy(rng.random((2, 9)) + 0.1)
        mass = torch.from_numpy(rng.random((2, 9)))
        w = torch.from_numpy(rng.random((2, 4, 9))) * mdp.available
        ev = mdp.expect(v)
        assert torch.allclose(mdp.expect_sum(v, w), (w * ev).sum(1), atol=1e-12)
        out = torch.full((2, 9), 7.0, dtype=torch.float64)  # out= is overwritten, not added to
        assert torch.allclose(mdp.push_weighted(mass, w, out=out), mdp.push(w * mass[:, None]), atol=1e-12)
        assert torch.allclose(out, mdp.push(w * mass[:, None]), atol=1e-12)
        acc = torch.zeros(2, 4, 9, dtype=torch.float64)
        mdp.accumulate_successor(acc, mass, v)
        assert torch.allclose(acc * w, mass[:, None] * ev * w, atol=1e-12)
        den = torch.from_numpy(rng.random((2, 9)))
        scaled = mdp.scale_by_successor(w.clone(), v, den)
        assert torch.allclose(scaled, w * ev * den[:, None], atol=1e-12)


def test_tabular_batching_and_errors():
    nxt = torch.tensor([[1, 0], [1, 1]])
    mdp = TabularMDP(nxt, batch_size=3, terminal=torch.tensor([False, True]))
    assert mdp.batch_size == 3 and mdp.n_states == 2 and mdp.n_actions == 2
    assert mdp.select([0, 2]).batch_size == 2
    with pytest.raises(ValueError, match="outside"):
        TabularMDP(torch.tensor([[0, 5], [1, 1]]))
    with pytest.raises(ValueError, match="sums to"):
        TabularMDP(torch.tensor([[[0, 1]], [[1, 0]]]), prob=torch.tensor([[[0.5, 0.4]], [[0.5, 0.5]]]))
    with pytest.raises(ValueError, match="no available action"):
        TabularMDP(nxt, available=torch.tensor([[False, False], [True, True]]))
    with pytest.raises(TypeError, match="integer"):
        TabularMDP(torch.tensor([[0.0, 1.0]]))
    # Unavailable actions may point anywhere.
    TabularMDP(torch.tensor([[0, -1], [1, 1]]), available=torch.tensor([[True, False], [True, True]]))
