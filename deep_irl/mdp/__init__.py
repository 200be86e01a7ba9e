"""MDPs as transition operators: grids (stencil moves), lattices (sparse next-state tables) and
kinematic state lattices (poses joined by motion primitives).

All expose the same small interface that :mod:`deep_irl.planning` needs:
``expect(values) -> (B, A, *state)``, ``push(mass) -> (B, *state)``, ``successors_at``,
``available``, ``choice_mask``, ``terminal``, ``state_mask``, ``state_shape``.
"""

from deep_irl.mdp.grid import GridMDP, pad_maps
from deep_irl.mdp.moves import MOVES_4, MOVES_8, move_index, moves_for, valid_moves
from deep_irl.mdp.primitives import PrimitiveError, PrimitiveSet, generate_primitives, read_primitives
from deep_irl.mdp.state_lattice import StateLatticeMDP
from deep_irl.mdp.tabular import TabularMDP

MDP = GridMDP | TabularMDP | StateLatticeMDP

__all__ = [
    "GridMDP",
    "TabularMDP",
    "StateLatticeMDP",
    "PrimitiveSet",
    "PrimitiveError",
    "generate_primitives",
    "read_primitives",
    "MDP",
    "MOVES_4",
    "MOVES_8",
    "move_index",
    "moves_for",
    "valid_moves",
    "pad_maps",
]
