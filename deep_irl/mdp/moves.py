"""The grid move rule, in one place (numpy and torch alike).

* Action 0 is *stay* (0, 0); actions 1.. are the moves of the connectivity, (dr, dc) with
  dr = +1 one row down and dc = +1 one column right (:data:`MOVES_4`, :data:`MOVES_8`).
* A move from passable cell s is **valid** when its target is on the map and passable; a diagonal
  move also needs both orthogonal neighbours passable (no corner cutting). *Stay* is valid in
  every passable cell.

Every user (the MDP, the planner's kernels, least-cost paths, dataset validation, ROS path
densification) takes the rule from here; ``deep_irl.testing.dense`` keeps an independent copy on
purpose (an oracle shares no code with what it checks).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import torch
import torch.nn.functional as F

MOVES_4: tuple[tuple[int, int], ...] = ((0, 0), (-1, 0), (0, 1), (1, 0), (0, -1))
MOVES_8: tuple[tuple[int, int], ...] = MOVES_4 + ((-1, 1), (1, 1), (1, -1), (-1, -1))

Mask = TypeVar("Mask", np.ndarray, torch.Tensor)


def moves_for(connectivity: int) -> tuple[tuple[int, int], ...]:
    """The moves (stay first) of a 4- or 8-connected grid."""
    if connectivity == 4:
        return MOVES_4
    if connectivity == 8:
        return MOVES_8
    raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")


def is_diagonal(move: tuple[int, int]) -> bool:
    return move[0] != 0 and move[1] != 0


def move_index(dr: int, dc: int, connectivity: int = 8) -> int:
    """The action index of the move (dr, dc); ValueError if it is not one of the connectivity."""
    moves = moves_for(connectivity)
    try:
        return moves.index((int(dr), int(dc)))
    except ValueError:
        raise ValueError(f"({dr}, {dc}) is not a move of a {connectivity}-connected grid") from None


def move_indices(delta: np.ndarray, connectivity: int = 8) -> np.ndarray:
    """Action indices (K,) of the steps ``delta`` (K, 2) = (dr, dc); -1 where a step is no move."""
    delta = np.asarray(delta, dtype=np.int64).reshape(-1, 2)
    moves = np.asarray(moves_for(connectivity), dtype=np.int64)  # (A, 2)
    hit = (delta[:, None, :] == moves[None]).all(-1)  # (K, A)
    return np.where(hit.any(1), hit.argmax(1), -1)


def _pad(passable: Mask) -> Mask:
    """One impassable cell of border around the last two axes (off the map is a wall)."""
    if isinstance(passable, np.ndarray):
        return np.pad(passable, [(0, 0)] * (passable.ndim - 2) + [(1, 1), (1, 1)])
    return F.pad(passable, (1, 1, 1, 1), value=False)


def _at(pp: Mask, dr: int, dc: int, H: int, W: int) -> Mask:
    return pp[..., 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W]


def corner_mask(passable: Mask, dr: int, dc: int) -> Mask:
    """bool (..., H, W): both orthogonal neighbours of each cell towards (dr, dc) are passable."""
    H, W = passable.shape[-2:]
    pp = _pad(passable)
    return _at(pp, dr, 0, H, W) & _at(pp, 0, dc, H, W)


def valid_moves(passable: Mask, moves: Sequence[tuple[int, int]]) -> Mask:
    """bool (..., A, H, W) from passable (..., H, W): source passable, target on the map and
    passable, and for a diagonal both orthogonal neighbours passable. numpy in, numpy out;
    torch in, torch out."""
    H, W = passable.shape[-2:]
    pp = _pad(passable)
    out = []
    for dr, dc in moves:
        ok = passable & _at(pp, dr, dc, H, W)
        if dr != 0 and dc != 0:
            ok = ok & _at(pp, dr, 0, H, W) & _at(pp, 0, dc, H, W)
        out.append(ok)
    if isinstance(passable, np.ndarray):
        return np.stack(out, -3)
    return torch.stack(out, -3)


def steps_valid(passable: np.ndarray, src: np.ndarray, dst: np.ndarray, connectivity: int = 8) -> np.ndarray:
    """bool (K,): each step src -> dst (K, 2 cells, both on the map and passable) is one valid
    move (stay included) of the connectivity, without corner cutting."""
    src = np.asarray(src, dtype=np.int64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.int64).reshape(-1, 2)
    delta = dst - src
    ok = move_indices(delta, connectivity) >= 0
    diag = ok & (delta[:, 0] != 0) & (delta[:, 1] != 0)
    if diag.any():
        r, c = src[diag, 0], src[diag, 1]
        dr, dc = delta[diag, 0], delta[diag, 1]
        ok[diag] = passable[r + dr, c] & passable[r, c + dc]
    return ok


def corner_free(passable: np.ndarray, r: int, c: int, dr: int, dc: int) -> bool:
    """One diagonal step from (r, c) by (dr, dc) does not cut a corner (both orthogonal
    neighbours passable); orthogonal steps always pass."""
    if dr == 0 or dc == 0:
        return True
    return bool(passable[r + dr, c] and passable[r, c + dc])


def merge_corner_turns(path: np.ndarray, passable: np.ndarray, anchors: Sequence[bool]) -> np.ndarray:
    """A cell path (L, 2) of single moves with its orthogonal corner turns a -> b -> c replaced by
    the diagonal a -> c where that diagonal is valid (no corner cutting) and b is not an anchor
    (``anchors[k]``: cell k must stay on the path); greedy, left to right. How recorded paths and
    lattice paths become 8-connected grid paths."""
    path = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    out = [tuple(path[0])]
    k = 1
    while k < len(path):
        a, b = out[-1], tuple(path[k])
        if k + 1 < len(path) and not anchors[k]:
            c = tuple(path[k + 1])
            d1 = (b[0] - a[0], b[1] - a[1])
            d2 = (c[0] - b[0], c[1] - b[1])
            unit = abs(d1[0]) + abs(d1[1]) == 1 and abs(d2[0]) + abs(d2[1]) == 1
            perpendicular = unit and d1[0] * d2[0] + d1[1] * d2[1] == 0
            # b is passable (on the path); the diagonal a -> c must not cut the other corner.
            if perpendicular and corner_free(passable, a[0], a[1], c[0] - a[0], c[1] - a[1]):
                out.append(c)
                k += 2
                continue
        out.append(b)
        k += 1
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def batched_mask(mask, who: str, what: str = "passable") -> torch.Tensor:
    """A bool (H, W) or (B, H, W) map mask as (B, H, W); ``who`` names the caller in errors."""
    mask = torch.as_tensor(mask)
    if mask.dtype != torch.bool:
        raise TypeError(f"{who}: {what} must be a bool tensor, got {mask.dtype}")
    if mask.ndim == 2:
        mask = mask.unsqueeze(0)
    if mask.ndim != 3:
        raise ValueError(f"{who}: {what} must be (H, W) or (B, H, W), got shape {tuple(mask.shape)}")
    return mask
