"""MDPs as transition operators: grids (stencil moves) and lattices (sparse next-state tables).

Both expose the same small interface that :mod:`deep_irl.planning` needs:
``expect(values) -> (B, A, *state)``, ``push(mass) -> (B, *state)``, ``successors_at``,
``available``, ``choice_mask``, ``terminal``, ``state_mask``, ``state_shape``.
"""

from deep_irl.mdp.grid import MOVES_4, MOVES_8, GridMDP, pad_maps
from deep_irl.mdp.tabular import TabularMDP

MDP = GridMDP | TabularMDP

__all__ = ["GridMDP", "TabularMDP", "MDP", "MOVES_4", "MOVES_8", "pad_maps"]
