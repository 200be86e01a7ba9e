"""Fused whole-step kernels of the partition form on a pose lattice (:class:`~deep_irl.mdp.StateLatticeMDP`).

The grid kernels' pattern (:mod:`deep_irl.planning.grid_kernels`) on the (K, H, W) pose lattice:
every per-pose tensor of the recursion is zero-padded by the primitives' reach m (``mdp.margin``)
and flattened per map, (B, P) with P = K Hp Wp (Hp = H + 2m, Wp = W + 2m), heading k's padded
plane at [k Hp Wp, (k + 1) Hp Wp). A step computes, per heading, one contiguous range of length
L = H Wp - 2m from (k Hp + m) Wp + m (rows m..m + H - 1, the pad columns between them included),
and an end pose (k_end, r + dr, c + dc) is the flat offset (k_end Hp + m + dr) Wp + m + dc: every
primitive is one shifted 1-D view.

The edge weights are one plane per *move* (a (heading, action) pair with a primitive, and the stay
action of every heading): (M, B, Hp Wp), move i's weights on its start heading's padded plane,
0 on the pads and where the action is unavailable. A kernel that renews them writes into another
(M, B, Hp Wp) tensor, each plane's range once. They carry the state weight
w(s) of their source pose (state rewards) or exp(r(s, a) - max r) (state-action rewards), so no
kernel reads a reward.

A step runs one call per heading (:class:`LatticeSteps`): compiled, the geometry passed as
dynamic integers, so one compilation serves every heading and primitive set (compiling every
primitive into one graph took 1924 s at K = 16); uncompiled, the same functions run eagerly (the
fallback where compiling fails; an eager plan keeps the MDP's own layout and operators,
:mod:`deep_irl.planning.partition`). ``geo`` = (by_head, by_end): per heading the moves starting
there, ``(i, k_end, dr, dc)``, and per heading the moves ending there, ``(i, k, dr, dc)``.
"""

from __future__ import annotations

import torch

from deep_irl.mdp import StateLatticeMDP
from deep_irl.planning import workspace as ws

Geo = tuple[tuple[tuple[int, int, int, int], ...], tuple[tuple[tuple[int, int, int, int], ...], ...]]


# ---------------------------------------------------------------------- layout
def lattice_moves(mdp: StateLatticeMDP) -> list[tuple[int, int, int, int, int]]:
    """The moves of ``mdp`` in plane order: (k, a, k_end, dr, dc), by heading k (each heading's
    planes one consecutive run, which the compiled kernels write as one block), within a heading
    its primitives in action order, then the stay action's (k, A - 1, k, 0, 0)."""
    moves = [(k, a, ke, dr, dc) for k, a, _, ke, dr, dc in mdp._moves]
    if mdp.stay:
        moves += [(k, mdp.n_actions - 1, k, 0, 0) for k in range(mdp.n_headings)]
    return sorted(moves, key=lambda mv: (mv[0], mv[1]))


def geometry(moves, K: int) -> Geo:
    """``geo`` of a move list (module docstring)."""
    by_head = tuple(
        tuple((i, ke, dr, dc) for i, (k, _, ke, dr, dc) in enumerate(moves) if k == h) for h in range(K)
    )
    by_end = tuple(
        tuple((i, k, dr, dc) for i, (k, _, ke, dr, dc) in enumerate(moves) if ke == h) for h in range(K)
    )
    return by_head, by_end


def _len(Hp: int, Wp: int, m: int) -> int:
    return (Hp - 2 * m) * Wp - 2 * m


def at(x: torch.Tensor, k: int, dr: int, dc: int, Hp: int, Wp: int, m: int) -> torch.Tensor:
    """Heading k's computed range of a flat (B, K Hp Wp) tensor shifted by (dr, dc): (B, L)."""
    return x.narrow(-1, (k * Hp + m + dr) * Wp + m + dc, _len(Hp, Wp, m))


def plane(e: torch.Tensor, dr: int, dc: int, Hp: int, Wp: int, m: int) -> torch.Tensor:
    """The computed range of one weight plane (B, Hp Wp) shifted by (dr, dc): (B, L)."""
    return e.narrow(-1, (m + dr) * Wp + m + dc, _len(Hp, Wp, m))


def _head_norms(mx, mn):
    """Per map, from its headings' maxima and minima over states: the divisor m (the maximum, 1
    where it is 0) and the smallest Y / m."""
    mx = torch.where(mx > 0, mx, torch.ones_like(mx))
    return mx, mn / mx


def _fold(acc, v, op):
    return v if acc is None else op(acc, v)


def _log_z(z, inv_m):
    return torch.log(torch.where(z > 0, z * inv_m, torch.ones_like(z)))


# ---------------------------------------------------------------------- eager helpers (once per plan)
def weights_from_offsets(
    base: torch.Tensor, o: torch.Tensor, geo: Geo, Hp: int, Wp: int, m: int
) -> torch.Tensor:
    """E_i(s) = base_i(s) exp(o(end of i) - o(s)) as (M, B, Hp Wp) planes (zero pads) from flat
    padded float64 offsets ``o`` (B, K Hp Wp)."""
    E = ws.zeros(base.shape, base.dtype, base.device)
    for k, group in enumerate(geo[0]):
        oc = at(o, k, 0, 0, Hp, Wp, m)
        for i, ke, dr, dc in group:
            b = plane(base[i], 0, 0, Hp, Wp, m)
            diff = (at(o, ke, dr, dc, Hp, Wp, m) - oc).masked_fill(b == 0, 0.0)
            torch.mul(torch.exp(diff).to(b.dtype), b, out=plane(E[i], 0, 0, Hp, Wp, m))
    return E


def move_planes(x: torch.Tensor, moves, m: int) -> torch.Tensor:
    """(B, A, K, H, W) per-(pose, action) values -> (M, B, Hp Wp) zero-padded move planes."""
    B, _, _, H, W = x.shape
    Hp, Wp = H + 2 * m, W + 2 * m
    out = ws.zeros((len(moves), B, Hp, Wp), x.dtype, x.device)
    for i, (k, a, _, _, _) in enumerate(moves):
        out[i, :, m : m + H, m : m + W] = x[:, a, k]
    return out.view(len(moves), B, Hp * Wp)


def unplane(sa: torch.Tensor, moves, n_actions: int, shape, m: int) -> torch.Tensor:
    """(M, B, Hp Wp) move planes -> (B, A, K, H, W) (0 for actions without a move)."""
    K, H, W = shape
    M, B, _ = sa.shape
    Hp, Wp = H + 2 * m, W + 2 * m
    v = sa.view(M, B, Hp, Wp)[:, :, m : m + H, m : m + W]
    out = sa.new_zeros((B, n_actions, K, H, W))
    for i, (k, a, _, _, _) in enumerate(moves):
        out[:, a, k] = v[i]
    return out


# ---------------------------------------------------------------------- step kernels, one heading per call
# One call computes one heading's range of a step, (B, L), through torch.compile or eagerly (the
# same functions). The geometry comes in as Python ints (flat offsets into the (B, K Hp Wp)
# layout, the first move plane i0 of the heading), dynamic (symbolic) in the compiled graph, so
# one compilation per kernel and number of moves serves every heading, map size and primitive
# set: compile time does not grow with K (unrolling all 80 primitives of K = 16 into each graph
# took 1924 s to compile). Every loop is a contiguous 1-D range per map (vectorised). Every
# output tensor is written once per call, as one narrow range (two writes into one tensor in a
# graph made inductor copy the whole tensor for each: 50-300x slower, measured); a heading's move
# planes are the consecutive run from i0 of ``E`` / ``E_out`` / ``sa`` (M, B, Hp Wp), so they are
# written as one block. Each call costs some 80 us of dynamo and wrapper overhead (measured, one
# thread), a sixth of one heading's work at N = 128, B = 8; four headings per call (one stacked
# write) ran 25-30% slower and compiled 2.5x longer, so a call holds one heading.
def _sum_moves(zp, E, offs, i0, e0: int, L: int):
    """sum over a heading's moves (planes i0, i0 + 1, ...) of E(s) z(end pose at offset off)."""
    y = None
    for n, off in enumerate(offs):
        v = E[i0 + n].narrow(-1, e0, L) * zp.narrow(-1, off, L)
        y = v if y is None else y + v
    return y


def _finish(y, goal_block, gfac, pen, out, base: int, L: int):
    """Add the goals' term, write Y_t's range, return its (max, min over states) per map."""
    if goal_block is not None:
        y = y + (goal_block.narrow(-1, base, L) * gfac.unsqueeze(-1)).to(y.dtype)
    out.narrow(-1, base, L).copy_(y)
    return y.amax(-1), (y + pen.narrow(-1, base, L)).amin(-1)


def back_head(zp, E, inv_m, pen, goal_block, gfac, out, offs, i0: int, base: int, e0: int, L: int):
    """A backward step on one heading (the grid's :func:`~deep_irl.planning.grid_kernels.back_step`):
    Y_t(k, s) = 1 / m_{t+1} sum_{moves i of k} E_i(s) Y_{t+1}(end of i) (+ the goals' term), its
    range at ``base`` of ``out``; ``offs``: the end poses' flat offsets of its moves."""
    y = _sum_moves(zp, E, offs, i0, e0, L) * inv_m.unsqueeze(-1)
    return _finish(y, goal_block, gfac, pen, out, base, L)


def open_head(
    zp, E, E_out, pen, goal_block, gfac, out, offs, i0: int, base: int, e0: int, L: int, check: bool = True
):
    """A block's first step on one heading (the grid's ``back_open``; the offsets are absorbed
    apart, :func:`absorb_flat`): E_new_i(s) = E_i(s) Y_{t+1}(end of i) / Y_{t+1}(s) into ``E_out``,
    Y_t = sum_i E_new_i (+ goals). Returns (max, min over states, smallest nonzero and largest new
    weight) per map (``check=False``: None for the last two, the weights' range unchecked)."""
    z = zp.narrow(-1, base, L)
    rinv = torch.where(z > 0, 1.0 / z, torch.zeros_like(z))
    es = [E[i0 + n].narrow(-1, e0, L) * zp.narrow(-1, off, L) * rinv for n, off in enumerate(offs)]
    E_out.narrow(0, i0, len(es)).narrow(-1, e0, L).copy_(torch.stack(es))
    y = emax = emin = None
    for e in es:
        y = _fold(y, e, torch.add)
        if check:
            emax = _fold(emax, e.amax(-1), torch.maximum)
            emin = _fold(
                emin, torch.where(e > 0, e, torch.full_like(e, float("inf"))).amin(-1), torch.minimum
            )
    mx, mn = _finish(y, goal_block, gfac, pen, out, base, L)
    return mx, mn, emin, emax


def fwd_head(qp, E, yn, scale, q_out, total, terms, base: int, L: int, opening: bool):
    """A forward step into one end heading (q_t = d_t / Y_t, the grid's ``fwd_step``):
    p(s') = sum over the moves i into it of (E_i q_k)(s' - d_i), ``terms`` = (plane i, its offset,
    the source pose's offset) per move; q_{t+1} = p / m_{t+1} (``opening``: p / Y_{t+1}) into
    ``q_out`` and total += Y_{t+1} q_{t+1}, at ``base``."""
    p = None
    for n in range(0, len(terms), 3):
        v = E[terms[n]].narrow(-1, terms[n + 1], L) * qp.narrow(-1, terms[n + 2], L)
        p = v if p is None else p + v
    y = yn.narrow(-1, base, L)
    q = p * torch.where(y > 0, 1.0 / y, torch.zeros_like(y)) if opening else p * scale.unsqueeze(-1)
    q_out.narrow(-1, base, L).copy_(q)
    t = total.narrow(-1, base, L)
    t.copy_(t + y * q)


def renew_head(E, yt, E_out, offs, i0: int, base: int, e0: int, L: int):
    """The forward pass walking a block back on one heading: E_old_i(s) = E_i(s) Y_t(s) / Y_t(end of i)."""
    y = yt.narrow(-1, base, L)
    es = []
    for n, off in enumerate(offs):
        z = yt.narrow(-1, off, L)
        es.append(E[i0 + n].narrow(-1, e0, L) * y * torch.where(z > 0, 1.0 / z, torch.zeros_like(z)))
    E_out.narrow(0, i0, len(es)).narrow(-1, e0, L).copy_(torch.stack(es))


def mass_head(qp, E, yn, scale, sa, offs, i0: int, base: int, e0: int, L: int, opening: bool):
    """Per move of one heading, sa_i += d_t(s) pi_t(a_i|s) = q_t(s) E_i(s) Z_{t+1}(end of i), Z_{t+1}
    as step t reads it (Y_{t+1} / m_{t+1}, or 1 on the states when step t opened a block)."""
    q = qp.narrow(-1, base, L)
    ms = []
    for n, off in enumerate(offs):
        y = yn.narrow(-1, off, L)
        zr = (y > 0).to(y.dtype) if opening else y * scale.unsqueeze(-1)
        ms.append(q * E[i0 + n].narrow(-1, e0, L) * zr)
    s = sa.narrow(0, i0, len(ms)).narrow(-1, e0, L)
    s.copy_(s + torch.stack(ms))


def absorb_flat(zp, o, inv_m, o_out):
    """A block's opening: o_new = o + log Z_{t+1} (Z = Y inv_m) over the whole flat layout in one
    loop (Y is 0 off the states, so the pads keep o = 0)."""
    o_out.copy_(o + _log_z(zp, inv_m.unsqueeze(-1)).to(o.dtype))


class LatticeSteps:
    """The partition form's step kernels for one pose-lattice problem, one call per heading,
    compiled (``use_compiled``) or eager (the same functions), with the moves and the padded
    sizes bound: the same methods and arguments as :class:`~deep_irl.planning.grid_kernels.GridSteps`
    (plus :meth:`action_mass`), so the recursion and the forward pass drive both alike. A heading
    no move starts from (or none ends in) is filled eagerly."""

    def __init__(self, geo: Geo, Hp: int, Wp: int, m: int, has_goals: bool, use_compiled: bool, mode) -> None:
        self.compiled, self.has_goals, self.mode = use_compiled, has_goals, mode
        self._kernels: dict = {}
        self.L = _len(Hp, Wp, m)
        self.e0 = m * Wp + m  # a heading's range within its plane (and a move plane's)
        # per heading: its range's offset, its first move plane, its moves' end poses' offsets
        self.heads = []
        for k, group in enumerate(geo[0]):
            planes = [i for i, _, _, _ in group]
            if planes and planes != list(range(planes[0], planes[0] + len(planes))):
                raise ValueError(
                    "lattice_kernels: a heading's move planes must be consecutive (lattice_moves)"
                )
            offs = tuple((ke * Hp + m + dr) * Wp + m + dc for _, ke, dr, dc in group)
            self.heads.append(((k * Hp + m) * Wp + m, planes[0] if planes else 0, offs))
        # per end heading: its range's offset, (plane, plane offset, source offset) per move into it
        self.ends = []
        for ke, group in enumerate(geo[1]):
            terms = tuple(
                v
                for i, k, dr, dc in group
                for v in (i, (m - dr) * Wp + m - dc, (k * Hp + m - dr) * Wp + m - dc)
            )
            self.ends.append(((ke * Hp + m) * Wp + m, terms))

    def _kernel(self, fn, *variant):
        """The kernel of ``fn`` for a variant, looked up once per instance (a step makes one call
        per heading)."""
        key = (fn, variant)
        k = self._kernels.get(key)
        if k is None:
            from deep_irl.planning import compiled as ck

            k = ck.kernel((fn, fn), ("lattice-head", fn.__name__, *variant), self.compiled, self.mode)
            self._kernels[key] = k
        return k

    def _empty_head(self, out, pen, goal_block, gfac, base: int):
        """Y_t on a heading no move starts from: the goals' term only."""
        y = torch.zeros_like(out.narrow(-1, base, self.L))
        return _finish(y, goal_block, gfac, pen, out, base, self.L)

    def back_step(self, zp, E, inv_m, pen, goal_block, gfac, out):
        mx, mn = [], []
        for base, i0, offs in self.heads:
            if offs:
                fn = self._kernel(back_head, len(offs), goal_block is None)
                a, b = fn(zp, E, inv_m, pen, goal_block, gfac, out, offs, i0, base, self.e0, self.L)
            else:
                a, b = self._empty_head(out, pen, goal_block, gfac, base)
            mx.append(a)
            mn.append(b)
        return _head_norms(torch.stack(mx).amax(0), torch.stack(mn).amin(0))

    def absorb(self, zp, o, inv_m, o_out):
        self._kernel(absorb_flat)(zp, o, inv_m, o_out)

    def back_open(self, zp, E, E_out, pen, goal_block, gfac, out, o=None, inv_m=None, o_out=None, check=True):
        if o is not None:  # the offsets first, in one pass of their own
            self.absorb(zp, o, inv_m, o_out)
        mx, mn, emin, emax = [], [], [], []
        for base, i0, offs in self.heads:
            if not offs:
                a, b = self._empty_head(out, pen, goal_block, gfac, base)
                mx.append(a)
                mn.append(b)
                continue
            fn = self._kernel(open_head, len(offs), goal_block is None, check)
            a, b, c, d = fn(zp, E, E_out, pen, goal_block, gfac, out, offs, i0, base, self.e0, self.L, check)
            mx.append(a)
            mn.append(b)
            emin.append(c)
            emax.append(d)
        mx, ratio = _head_norms(torch.stack(mx).amax(0), torch.stack(mn).amin(0))
        if not check:
            return mx, ratio, None, None
        if not emin:  # no moves at all: no weights to check
            emin = emax = [torch.ones_like(mx)]
        return mx, ratio, torch.stack(emin).amin(0), torch.stack(emax).amax(0)

    def fwd_step(self, qp, E, yn, scale, q_out, total, opening: bool):
        for base, terms in self.ends:
            if terms:
                fn = self._kernel(fwd_head, len(terms), opening)
                fn(qp, E, yn, scale, q_out, total, terms, base, self.L, opening)
            else:  # no move ends in this heading: no mass arrives
                q_out.narrow(-1, base, self.L).zero_()

    def renew_back(self, E, yt, E_out):
        for base, i0, offs in self.heads:
            if offs:
                self._kernel(renew_head, len(offs))(E, yt, E_out, offs, i0, base, self.e0, self.L)

    def action_mass(self, qp, E, yn, scale, sa, opening: bool):
        for base, i0, offs in self.heads:
            if offs:
                fn = self._kernel(mass_head, len(offs), opening)
                fn(qp, E, yn, scale, sa, offs, i0, base, self.e0, self.L, opening)
