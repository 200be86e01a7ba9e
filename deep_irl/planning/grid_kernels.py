"""Fused stencil kernels for deterministic grid maps (no (B, A, H, W) tensors per step).

Two recursions use them:

* log space: V_t = r + LSE_a [V_{t+1}(s + m_a) + mask_a(s)] and the matching forward pass
  d_{t+1}(s') = exp(V_{t+1}(s') + LSE_a [X(s' - m_a) + mask'_a(s')]) with X = log(d) - (V_t - r),
  an exact rewrite of d_{t+1}(s') = sum_{(s, a) -> s'} d_t(s) pi_t(a|s) for deterministic moves;
* partition (Z) space: sums of shifted views weighted by per-move edge weights (the move rule,
  the stay weight and the per-cell offsets folded into one tensor per block of steps).

Masks: a shifted view of a padded array already gives "nothing" off the map, and impassable cells
hold NEG (log) or 0 (Z); only the corner rule of diagonal moves and, for ``invalid="stay"``, the
extra weight of the stay action need explicit tensors. ``torch.compile`` can fuse each step into
one loop (``compile=True`` in the planner).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from deep_irl.mdp import GridMDP
from deep_irl.mdp.moves import corner_mask, is_diagonal
from deep_irl.planning.cache import mdp_cache

# A finite stand-in for -inf: CPU kernels (eager exp, inductor's generated loops) are many
# times slower on infinities. Sums of a few of these stay finite in float32.
NEG = -1e30
EXP_FLOOR = -80.0  # exp(-80) ~ 1.8e-35: a normal float32, and negligible next to exp(0)
LOG_FLOOR = 1e-37  # smallest argument passed to log (normal in float32)


@dataclass
class GridStencil:
    """Per-(MDP, dtype) constants of the fused kernels."""

    moves: tuple[tuple[int, int], ...]
    log_corner: torch.Tensor | None  # (n_diag, B, H, W) 0 or NEG: corner rule at the source cell
    log_corner_rev: torch.Tensor | None  # same rule indexed at the target cell (reverse move)
    stay_weight: torch.Tensor | None  # (B, H, W): 1 + invalid moves that stay put ("stay" mode)
    log_stay_weight: torch.Tensor | None


def stencil(mdp: GridMDP, dtype: torch.dtype) -> GridStencil:
    """The cached stencil constants of ``mdp`` for ``dtype``."""
    cache = mdp_cache(mdp)
    key = ("stencil", dtype)
    if key in cache:
        return cache[key]
    passable = mdp.state_mask
    diags = [m for m in mdp.moves if is_diagonal(m)]
    log_corner = log_corner_rev = None
    if diags:
        # The corner rule at the source cell, and the same rule seen from the target (reverse move).
        c = torch.stack([corner_mask(passable, dr, dc) for dr, dc in diags]).to(dtype)
        cr = torch.stack([corner_mask(passable, -dr, -dc) for dr, dc in diags]).to(dtype)
        log_corner = (1 - c) * NEG  # 0 or NEG
        log_corner_rev = (1 - cr) * NEG
    stay_weight = log_stay_weight = None
    if mdp.invalid == "stay":
        stay_weight = (1 + (mdp.available & ~mdp.valid).sum(1)).to(dtype) * passable
        log_stay_weight = torch.log(stay_weight.clamp(min=1))
    out = GridStencil(tuple(mdp.moves), log_corner, log_corner_rev, stay_weight, log_stay_weight)
    cache[key] = out
    return out


def _views(xp: torch.Tensor, moves, H: int, W: int, sign: int) -> list[torch.Tensor]:
    """The (..., H, W) windows of a (..., H + 2, W + 2) padded array shifted by ``sign * m_a``.

    One ``as_strided`` per move instead of a slice per dimension: at small maps the planner's
    step is bound by op dispatch, and the slices were a third of it (measured at N=64, B=1).
    Under autograd the slices stay (their backward is a plain copy; as_strided's is not)."""
    if xp.requires_grad:
        return [
            xp[..., 1 + sign * dr : 1 + sign * dr + H, 1 + sign * dc : 1 + sign * dc + W] for dr, dc in moves
        ]
    st = xp.stride()
    size = (*xp.shape[:-2], H, W)
    base = xp.storage_offset()
    return [
        xp.as_strided(size, st, base + (1 + sign * dr) * st[-2] + (1 + sign * dc) * st[-1])
        for dr, dc in moves
    ]


def lse_stencil(x: torch.Tensor, moves, log_corner, log_stay, sign: int) -> tuple[torch.Tensor, torch.Tensor]:
    """LSE over the stencil: out(s) = log sum_a exp(x(s + sign * m_a)) with masks; x holds NEG off-states.

    Returns ``(out, empty)``: ``empty`` marks cells where no term is finite (``out`` is 0 there).
    Exponent arguments are floored at ``EXP_FLOOR`` (a term that small is below float64
    resolution next to the largest term, which is exp(0)): CPU exp is many times slower on
    arguments that underflow.
    """
    H, W = x.shape[-2:]
    xp = F.pad(x, (1, 1, 1, 1), value=NEG)
    views = _views(xp, moves, H, W, sign)
    if log_stay is not None:
        views[0] = views[0] + log_stay
    if log_corner is not None:
        k = 0
        for i, (dr, dc) in enumerate(moves):
            if dr != 0 and dc != 0:
                views[i] = views[i] + log_corner[k]
                k += 1
    m = views[0]
    for v in views[1:]:
        m = torch.maximum(m, v)
    empty = m <= 0.5 * NEG
    m = m.masked_fill(empty, 0.0)
    acc = torch.exp(torch.clamp(views[0] - m, min=EXP_FLOOR))
    for v in views[1:]:
        acc = acc + torch.exp(torch.clamp(v - m, min=EXP_FLOOR))
    return (m + torch.log(acc)).masked_fill(empty, 0.0), empty


# ---------------------------------------------------------------------- log-space steps
def log_value_step(v_next, reward, terminal_shift, state_mask, terminal, moves, log_corner, log_stay):
    """V_t for state reward r and deterministic moves (terminal cells: r - ``terminal_shift``).

    ``v_next`` must hold NEG on impassable cells, and so does the result (masking the *input*
    inside the stencil makes inductor's loop several times slower); the planner zeroes them at
    the end.
    """
    lse, empty = lse_stencil(v_next, moves, log_corner, log_stay, +1)
    v = torch.where(empty, NEG, reward + lse)  # nothing reachable (reach_goal): stays "minus infinity"
    v = torch.where(terminal, reward - terminal_shift, v)
    return torch.where(state_mask, v, NEG)


def log_visit_step(d, v_t, v_next, reward, live, state_mask, moves, log_corner_rev, log_stay):
    """d_{t+1} from d_t: pull the policy-weighted mass of every predecessor, in log space."""
    mass = d * live
    has = mass > 0
    x = torch.log(mass.clamp(min=LOG_FLOOR)) - (v_t - reward)
    x = x.masked_fill(~has, NEG)
    lse, empty = lse_stencil(x, moves, log_corner_rev, log_stay, -1)
    arg = v_next + lse
    out = torch.exp(arg.clamp(min=EXP_FLOOR))
    return out.masked_fill(empty | (arg < EXP_FLOOR) | ~state_mask, 0.0)


# ---------------------------------------------------------------------- partition steps
def renew_weights(weights, num, den, moves) -> torch.Tensor:
    """In place: weights_a(s) *= num(s + m_a) * den(s), for (A, B, H, W) weights.

    When a block absorbs Z into the per-cell offsets (o_new = o_old + log Z),
    E_new = E_old * Z(s + m_a) / Z(s): ``num`` = Z, ``den`` = 1 / Z (0 where Z is 0), no exp and
    no float64 pass; ``num`` = 1 / Z, ``den`` = Z undoes it (the forward pass walks the blocks
    back). Moves into cells where ``num`` is 0 have weight 0 already (walls).
    """
    H, W = weights.shape[-2:]
    views = _views(F.pad(num, (1, 1, 1, 1)), moves, H, W, +1)
    for w, v in zip(weights.unbind(0), views, strict=True):
        w.mul_(v).mul_(den)
    return weights


def reverse_weights(weights, moves) -> torch.Tensor:
    """E'_a(s') = E_a(s' - m_a): the edge weights indexed at the target (for the forward pass)."""
    H, W = weights.shape[-2:]
    wp = F.pad(weights, (1, 1, 1, 1))
    return torch.stack(
        [wp[i, :, 1 - dr : 1 - dr + H, 1 - dc : 1 - dc + W] for i, (dr, dc) in enumerate(moves)]
    )


def weighted_stencil(x, moves, weights, sign: int, padded: bool = False) -> torch.Tensor:
    """out(s) = sum_a weights_a(s) x(s + sign * m_a), accumulated in place; ``x`` is padded here,
    or already zero-padded by one cell (``padded=True``: (..., H + 2, W + 2), no copy)."""
    if padded:
        H, W = x.shape[-2] - 2, x.shape[-1] - 2
    else:
        H, W = x.shape[-2:]
        x = F.pad(x, (1, 1, 1, 1))
    views = _views(x, moves, H, W, sign)
    ws = weights.unbind(0)
    acc = views[0] * ws[0]
    for v, w in zip(views[1:], ws[1:], strict=True):
        acc.addcmul_(v, w)
    return acc


def z_value_step(z_next_padded, w_live, goal_term, not_state, moves, weights, out):
    """One normalised backward step: Z_t / m_t written into ``out``, the per-map divisor m_t,
    each map's smallest Z_t.

    Y_t(s) = w(s) sum_a E_a(s) Z_{t+1}(s + m_a) on live cells plus ``goal_term`` (the terminal
    cells' exp(r(g)) in this step's units, or None); m_t is the per-map maximum of Y_t.
    ``z_next_padded``: Z_{t+1} zero-padded by one cell (the planner stores Z that way, so no step
    copies it into a padded array); ``out``: the interior of the padded store of Z_t.
    ``not_state`` (B, H, W) bool: the impassable cells (left out of the smallest Z).
    """
    y = weighted_stencil(z_next_padded, moves, weights, +1, padded=True).mul_(w_live)
    if goal_term is not None:
        y.add_(goal_term)
    m = y.reshape(y.shape[0], -1).amax(1)
    m = torch.where(m > 0, m, 1.0)
    z = torch.div(y, m.view(-1, 1, 1), out=out)
    return z, m, z.masked_fill(not_state, 1.0).reshape(z.shape[0], -1).amin(1)


def z_visit_step(d, z_t, z_next, w_live, norm, moves, rev_weights, u_padded):
    """d_{t+1}(s') = Z_{t+1}(s') sum_a E'_a(s') u(s' - m_a), u = d w / (Z_t m_t) (= d / S_t), with
    E'_a(s') = E_a(s' - m_a) (:func:`reverse_weights`). ``u_padded`` (B, H + 2, W + 2), zero on
    its border: scratch that u is written into (so no step pads it)."""
    # Floor of Z_t m_t: where Z_t is 0 (impassable cells) d is 0 too, so the floor only avoids
    # 0 / 0; a map whose Z fell that low on a state is replanned anyway.
    u = torch.mul(d, w_live, out=u_padded[:, 1:-1, 1:-1])
    u.div_((z_t * norm).clamp_min_(torch.finfo(z_t.dtype).tiny))
    return weighted_stencil(u_padded, moves, rev_weights, -1, padded=True).mul_(z_next)


_COMPILED: dict = {}


def maybe_compiled(fn, compile: bool):
    """``fn`` or its torch.compile'd version (compiled once per process)."""
    if not compile:
        return fn
    if fn not in _COMPILED:
        _COMPILED[fn] = torch.compile(fn, dynamic=False)
    return _COMPILED[fn]
