"""Fused stencil kernels for deterministic grid maps (no (B, A, H, W) tensors per step).

Two recursions use them:

* log space: V_t = r + LSE_a [V_{t+1}(s + m_a) + mask_a(s)] and the matching forward pass
  d_{t+1}(s') = exp(V_{t+1}(s') + LSE_a [X(s' - m_a) + mask'_a(s')]) with X = log(d) - (V_t - r),
  an exact rewrite of d_{t+1}(s') = sum_{(s, a) -> s'} d_t(s) pi_t(a|s) for deterministic moves;
* partition (Z) space: sums of shifted views weighted by per-move edge weights (the move rule,
  the stay weight and the per-cell offsets folded into one tensor per block of steps), on a flat
  padded layout where each whole step (stencil, per-map scale, the next divisor and the range
  check's minimum as fused reductions, the forward pass's accumulation) is one loop per map
  once compiled (:class:`GridSteps`, :mod:`deep_irl.planning.compiled`).

Masks: a shifted view of a padded array already gives "nothing" off the map, and impassable cells
hold NEG (log) or 0 (Z); only the corner rule of diagonal moves and, for ``invalid="stay"``, the
extra weight of the stay action need explicit tensors.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from deep_irl.mdp import GridMDP
from deep_irl.mdp.moves import corner_mask, is_diagonal
from deep_irl.planning import workspace as ws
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
# Layout. Every per-cell tensor of the partition form on a grid is zero-padded by one cell and
# flattened per map: (B, P) with P = (H + 2) Wp, Wp = W + 2 (edge weights (A, B, P); a kernel
# that renews them writes into a list of the planes of another (A, B, P) tensor, so that each
# plane's range is written in place: a copy into the range of a plane of one (A, B, P) argument
# made inductor rewrite all of it per plane). A step
# computes one contiguous range per map, [Wp + 1, Wp + 1 + L) with L = H Wp - 2 (rows 1..H,
# the pad columns between them included), so each step is a single 1-D loop per map with its
# per-map reductions in the same loop (inductor fuses them; a (B, H, W) loop nest over padded
# strides it does not), and the shifted views are flat offsets dr Wp + dc. Every edge weight is 0
# on the pad columns, so the step writes 0 there and the border stays zero.
#
# Each kernel below exists twice, with the same arguments and the same arithmetic: a functional
# form for torch.compile (``*`` names; one fused loop per step) and an eager form (``*_eager``,
# in place, the fewest ops: on small maps a step is bound by op dispatch). ``fused_kernels``
# picks the pair's member (deep_irl.planning.compiled runs and caches the compiled ones).


def region(x: torch.Tensor, Wp: int) -> torch.Tensor:
    """The computed range of a flat padded (..., P) tensor: (..., L), L = P - 2 Wp - 2."""
    return x.narrow(-1, Wp + 1, x.shape[-1] - 2 * Wp - 2)


def shifted(x: torch.Tensor, Wp: int, dr: int, dc: int) -> torch.Tensor:
    """The computed range of ``x`` shifted by (dr, dc): out[s] = x[s + dr Wp + dc]."""
    return x.narrow(-1, Wp + 1 + dr * Wp + dc, x.shape[-1] - 2 * Wp - 2)


def _norms(y: torch.Tensor, pen: torch.Tensor):
    """Per map: the divisor m (the maximum of y, 1 where it is 0) and min over states of y / m
    (``pen`` is 0 on states and +inf elsewhere)."""
    m = y.amax(-1)
    m = torch.where(m > 0, m, torch.ones_like(m))
    return m, (y + pen).amin(-1) / m


def back_step(zp, E, inv_m, pen, goal_block, gfac, out, moves, Wp: int):
    """One backward step, fused: Y_t(s) = 1 / m_{t+1} sum_a E_a(s) Y_{t+1}(s + m_a) (+ the goals'
    term ``goal_block * gfac``), written into ``out``'s range; returns (m_t, min_s Y_t / m_t).

    The stored slices hold Y_t = m_t Z_t (the per-map divisor of a step is folded into the next
    step's weights instead of a second pass over Z_t): ``zp`` is Y_{t+1}, ``inv_m`` 1 / m_{t+1}.
    The edge weights carry the state weight w(s) = exp(r(s) - max r) of their source cell."""
    y = None
    for i, (dr, dc) in enumerate(moves):
        v = shifted(zp, Wp, dr, dc) * region(E[i], Wp)
        y = v if y is None else y + v
    y = y * inv_m.unsqueeze(-1)
    if goal_block is not None:
        y = y + (region(goal_block, Wp) * gfac.unsqueeze(-1)).to(y.dtype)
    region(out, Wp).copy_(y)
    return _norms(y, region(pen, Wp))


def back_step_eager(zp, E, inv_m, pen, goal_block, gfac, out, moves, Wp: int):
    y = region(out, Wp)
    for i, (dr, dc) in enumerate(moves):
        if i == 0:
            torch.mul(shifted(zp, Wp, dr, dc), region(E[i], Wp), out=y)
        else:
            y.addcmul_(shifted(zp, Wp, dr, dc), region(E[i], Wp))
    y.mul_(inv_m.unsqueeze(-1))
    if goal_block is not None:
        y.add_((region(goal_block, Wp) * gfac.unsqueeze(-1)).to(y.dtype))
    return _norms(y, region(pen, Wp))


def absorb(zp, o, inv_m, o_out, Wp: int):
    """A block's opening: o_new = o + log Z_{t+1} on the states (Z = Y inv_m), into ``o_out``'s
    range (float64 offsets, the log in the slices' dtype)."""
    z = region(zp, Wp)
    lz = torch.log(torch.where(z > 0, z * inv_m.unsqueeze(-1), torch.ones_like(z)))
    region(o_out, Wp).copy_(region(o, Wp) + lz.to(o.dtype))


def absorb_eager(zp, o, inv_m, o_out, Wp: int):
    z = region(zp, Wp)
    lz = torch.where(z > 0, z * inv_m.unsqueeze(-1), torch.ones_like(z)).log_()
    torch.add(region(o, Wp), lz, out=region(o_out, Wp))


def back_open(zp, E, E_out, pen, goal_block, gfac, out, o, inv_m, o_out, moves, Wp: int, check: bool = True):
    """A block's first step: the offsets absorb Z_{t+1} (``o_out`` = o + log Z_{t+1}, as
    :func:`absorb`, unless ``o`` is None: done before, when the goals' term needs the new
    offsets), the edge weights are renewed into ``E_out`` (a list of planes) by the Z just
    absorbed, E_new_a(s) = E_a(s) Y_{t+1}(s + m_a) / Y_{t+1}(s) (no exp), and the step itself
    runs on Z_{t+1} = 1 in the new units (the states): Y_t = sum_a E_new_a (+ goals), in one
    pass. Returns (m_t, min_s Y_t / m_t, the smallest nonzero and the largest new weight per map).

    The weights' range is checked because the forward pass walks them back block by block
    (multiplying by the inverse ratios): a weight that fell below the normal floats (a move into
    a goal, whose value stays put while its neighbours' grow with the horizon) would come back
    with its rounding multiplied up. ``check=False`` (the forward pass reads the weights the
    backward pass kept, no walking back) skips it: (m_t, min ratio, None, None)."""
    z = region(zp, Wp)
    pos = z > 0
    if o is not None:
        lz = torch.log(torch.where(pos, z * inv_m.unsqueeze(-1), torch.ones_like(z)))
        region(o_out, Wp).copy_(region(o, Wp) + lz.to(o.dtype))
    rinv = torch.where(pos, 1.0 / z, torch.zeros_like(z))
    y = emax = emin = None
    inf = torch.full_like(z, float("inf"))
    for i, (dr, dc) in enumerate(moves):
        e = region(E[i], Wp) * shifted(zp, Wp, dr, dc) * rinv
        region(E_out[i], Wp).copy_(e)
        if not check:
            y = e if y is None else y + e
            continue
        epos = torch.where(e > 0, e, inf)
        if y is None:
            y, emax, emin = e, e, epos
        else:
            y, emax, emin = y + e, torch.maximum(emax, e), torch.minimum(emin, epos)
    if goal_block is not None:
        y = y + (region(goal_block, Wp) * gfac.unsqueeze(-1)).to(y.dtype)
    region(out, Wp).copy_(y)
    m, ratio = _norms(y, region(pen, Wp))
    if not check:
        return m, ratio, None, None
    return m, ratio, emin.amin(-1), emax.amax(-1)


def back_open_eager(
    zp, E, E_out, pen, goal_block, gfac, out, o, inv_m, o_out, moves, Wp: int, check: bool = True
):
    """(``E_out``: the (A, B, P) tensor itself.)"""
    if o is not None:
        absorb_eager(zp, o, inv_m, o_out, Wp)
    z = region(zp, Wp)
    rinv = torch.where(z > 0, z.reciprocal(), torch.zeros_like(z))
    y = region(out, Wp)
    for i, (dr, dc) in enumerate(moves):
        e = region(E_out[i], Wp)
        torch.mul(region(E[i], Wp), shifted(zp, Wp, dr, dc), out=e).mul_(rinv)
        if i == 0:
            y.copy_(e)
        else:
            y.add_(e)
    if goal_block is not None:
        y.add_((region(goal_block, Wp) * gfac.unsqueeze(-1)).to(y.dtype))
    m, ratio = _norms(y, region(pen, Wp))
    if not check:
        return m, ratio, None, None
    emin = torch.where(E_out > 0, E_out, float("inf")).amin(0).amin(-1)
    return m, ratio, emin, E_out.amax(0).amax(-1)


def fwd_step(qp, E, yn, scale, q_out, total, moves, Wp: int, opening: bool):
    """One forward step, fused, in the variable q_t = d_t / Y_t (the mass a state sends is
    pi_t(a|s) d_t(s) = E_a(s) Z_{t+1}(s + m_a) q_t(s), the state weight being in E):

        p(s') = sum_a (E_a q_t)(s' - m_a),  q_{t+1} = p / m_{t+1}  (``opening``: p / Y_{t+1}),
        total += Y_{t+1} q_{t+1}  (= d_{t+1}).

    ``yn``: the slice Y_{t+1}; ``scale``: 1 / m_{t+1} (unused when ``opening``: step t opened a
    block, so it read Z_{t+1} = 1 on the states, in units where Z_{t+1} m_{t+1} = Y_{t+1})."""
    p = None
    for i, (dr, dc) in enumerate(moves):
        v = shifted(E[i], Wp, -dr, -dc) * shifted(qp, Wp, -dr, -dc)
        p = v if p is None else p + v
    y = region(yn, Wp)
    if opening:
        q = p * torch.where(y > 0, 1.0 / y, torch.zeros_like(y))
    else:
        q = p * scale.unsqueeze(-1)
    region(q_out, Wp).copy_(q)
    t = region(total, Wp)
    t.copy_(t + y * q)


def fwd_step_eager(qp, E, yn, scale, q_out, total, moves, Wp: int, opening: bool):
    q = region(q_out, Wp)
    for i, (dr, dc) in enumerate(moves):
        if i == 0:
            torch.mul(shifted(E[i], Wp, -dr, -dc), shifted(qp, Wp, -dr, -dc), out=q)
        else:
            q.addcmul_(shifted(E[i], Wp, -dr, -dc), shifted(qp, Wp, -dr, -dc))
    y = region(yn, Wp)
    if opening:
        q.mul_(torch.where(y > 0, y.reciprocal(), torch.zeros_like(y)))
    else:
        q.mul_(scale.unsqueeze(-1))
    region(total, Wp).addcmul_(y, q)


def renew_back(E, yt, E_out, moves, Wp: int):
    """The forward pass walking a block back (step t - 1 opened it by absorbing Z_t):
    E_old_a(s) = E_a(s) Y_t(s) / Y_t(s + m_a), into ``E_out`` (a list of planes)."""
    r = torch.where(yt > 0, 1.0 / yt, torch.zeros_like(yt))
    y = region(yt, Wp)
    for i, (dr, dc) in enumerate(moves):
        region(E_out[i], Wp).copy_(region(E[i], Wp) * y * shifted(r, Wp, dr, dc))


def renew_back_eager(E, yt, E_out, moves, Wp: int):
    r = torch.where(yt > 0, yt.reciprocal(), torch.zeros_like(yt))
    y = region(yt, Wp)
    for i, (dr, dc) in enumerate(moves):
        torch.mul(region(E[i], Wp), shifted(r, Wp, dr, dc), out=region(E_out[i], Wp)).mul_(y)


#: Steps per grouped call (:func:`back_steps`, :func:`fwd_steps`): a block's steps besides the one
#: that opens it. A compiled call costs some 80 us of dynamo and wrapper time whatever its size,
#: as much as the step itself on a 16 x 64 x 64 batch; grouping the steps of a block makes it one
#: call instead of seven.
GROUP = 7


def back_steps(zp, E, inv_m, pen, outs, moves, Wp: int):
    """``len(outs)`` backward steps (:func:`back_step`, no goals) in one call, step i reading
    step i - 1's slice ``outs[i - 1]`` (the first ``zp``) and its divisor; returns the per-step
    (m, min ratio), each stacked (k, B)."""
    ms, ratios = [], []
    z = zp
    for out in outs:
        m, ratio = back_step(z, E, inv_m, pen, None, None, out, moves, Wp)
        # 1 / m, made to wait for the range check's minimum (ratio >= 0, so the term is 0): each
        # step's reductions then run in its own loop; without the dependency inductor gathered
        # the group's minima into the last step's loop (they all read ``pen``), so every step
        # also wrote y to a scratch buffer for it to read back (10% slower per step, measured)
        inv_m = 1.0 / (m + torch.clamp(ratio, max=0.0) * 0.0)
        ms.append(m)
        ratios.append(ratio)
        z = out
    return torch.stack(ms), torch.stack(ratios)


def fwd_steps(qp, E, yns, scales, q_outs, total, moves, Wp: int):
    """``len(yns)`` forward steps (:func:`fwd_step`, none opening a block) in one call: step i
    writes q_{t+i+1} into ``q_outs[i]`` (distinct slices: the next step reads their shifted views;
    an intermediate the compiler kept in registers was read through a pad, unvectorised, 3x
    slower, measured), every step's d_{t+1} is added to ``total`` in order, written once."""
    q, t = qp, region(total, Wp)
    for yn, scale, q_out in zip(yns, scales, q_outs, strict=True):
        p = None
        for i, (dr, dc) in enumerate(moves):
            v = shifted(E[i], Wp, -dr, -dc) * shifted(q, Wp, -dr, -dc)
            p = v if p is None else p + v
        qn = p * scale.unsqueeze(-1)
        region(q_out, Wp).copy_(qn)
        t = t + region(yn, Wp) * qn
        q = q_out
    region(total, Wp).copy_(t)


def weights_from_offsets(base: torch.Tensor, o: torch.Tensor, moves, Wp: int) -> torch.Tensor:
    """E_a(s) = base_a(s) exp(o(s + m_a) - o(s)) as flat padded (A, B, P) weights (zero pads)
    from flat padded float64 offsets ``o`` (B, P)."""
    E = ws.zeros(base.shape, base.dtype, base.device)
    oc = region(o, Wp)
    for i, (dr, dc) in enumerate(moves):
        b = region(base[i], Wp)
        diff = (shifted(o, Wp, dr, dc) - oc).masked_fill(b == 0, 0.0)
        torch.mul(torch.exp(diff).to(b.dtype), b, out=region(E[i], Wp))
    return E


# ---------------------------------------------------------------------- the floor
def stencil_floor(zp, E, out, moves, Wp: int):
    """The least a step of the recursion does, fused (the benchmark's floor): out = sum_a E_a(s)
    z(s + m_a) over the flat padded layout, one read of each weight and of z, one write."""
    y = None
    for i, (dr, dc) in enumerate(moves):
        v = shifted(zp, Wp, dr, dc) * region(E[i], Wp)
        y = v if y is None else y + v
    region(out, Wp).copy_(y)


FUSED = {
    "back_step": (back_step, back_step_eager),
    "back_open": (back_open, back_open_eager),
    "absorb": (absorb, absorb_eager),
    "fwd_step": (fwd_step, fwd_step_eager),
    "renew_back": (renew_back, renew_back_eager),
    "back_steps": (back_steps, back_steps),  # (compiled only: eager runs single steps)
    "fwd_steps": (fwd_steps, fwd_steps),
}


def maybe_compiled(fn, compile: bool):
    """``fn`` or its torch.compile'd version (log space's kernels; compiled once per process,
    with dynamic shapes so that a new map size or batch does not recompile)."""
    if compile is not True:
        return fn
    from deep_irl.planning.compiled import compiled

    return compiled(fn, ("log-space",), fullgraph=False)  # its views read storage offsets


class GridSteps:
    """The partition form's step kernels for one grid problem, compiled (``use_compiled``) or
    eager, with the moves and the padded row length bound. ``mode``: the ``compile`` setting
    (True or "auto": how a compile failure is handled, :func:`compiled.kernel`)."""

    def __init__(self, moves, Wp: int, has_goals: bool, use_compiled: bool, mode) -> None:
        from deep_irl.planning import compiled as ck

        self.moves, self.Wp, self.compiled, self.has_goals = tuple(moves), Wp, use_compiled, has_goals
        mv = self.moves

        def k(name, *variant):
            return ck.kernel(FUSED[name], (name, mv, *variant), use_compiled, mode)

        self._back_step = k("back_step", has_goals)
        self._back_open = {c: k("back_open", has_goals, c) for c in (True, False)}
        self._absorb = k("absorb")
        self._fwd = {False: k("fwd_step", False), True: k("fwd_step", True)}
        self._renew = k("renew_back")
        self._back_steps = k("back_steps", GROUP)
        self._fwd_steps = k("fwd_steps", GROUP)

    def back_step(self, zp, E, inv_m, pen, goal_block, gfac, out):
        return self._back_step(zp, E, inv_m, pen, goal_block, gfac, out, self.moves, self.Wp)

    def absorb(self, zp, o, inv_m, o_out):
        self._absorb(zp, o, inv_m, o_out, self.Wp)

    def back_open(self, zp, E, E_out, pen, goal_block, gfac, out, o=None, inv_m=None, o_out=None, check=True):
        """(``o``, ``inv_m``, ``o_out``: absorb in the same pass; None when done before.
        ``check``: the new weights' range too, :func:`back_open`.)"""
        planes = list(E_out.unbind(0)) if self.compiled else E_out
        return self._back_open[check](
            zp, E, planes, pen, goal_block, gfac, out, o, inv_m, o_out, self.moves, self.Wp, check
        )

    def back_steps(self, zp, E, inv_m, pen, outs):
        """GROUP backward steps in one call (compiled, no goals): :func:`back_steps`."""
        return self._back_steps(zp, E, inv_m, pen, outs, self.moves, self.Wp)

    def fwd_steps(self, qp, E, yns, scales, q_outs, total):
        """GROUP forward steps in one call (compiled): :func:`fwd_steps`."""
        self._fwd_steps(qp, E, yns, scales, q_outs, total, self.moves, self.Wp)

    def fwd_step(self, qp, E, yn, scale, q_out, total, opening: bool):
        self._fwd[opening](qp, E, yn, scale, q_out, total, self.moves, self.Wp, opening)

    def renew_back(self, E, yt, E_out):
        self._renew(E, yt, list(E_out.unbind(0)), self.moves, self.Wp)
