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

Two forms compute the same arithmetic: eager kernels (``*_eager``) that run each move's
multiply-add over all headings at once, and compiled per-heading kernels (``*_head``) for
torch.compile: one call per heading range per step, the geometry passed as dynamic integers, so
one compilation serves every heading and primitive set (compiling every primitive into one graph
took 1924 s at K = 16). ``geo`` = (by_head, by_end): per heading the moves starting there,
``(i, k_end, dr, dc)``, and per heading the moves ending there, ``(i, k, dr, dc)``.
"""

from __future__ import annotations

import torch

from deep_irl.mdp import StateLatticeMDP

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


def heads(x: torch.Tensor, Hp: int, Wp: int, m: int) -> torch.Tensor:
    """The computed ranges of a flat (B, K Hp Wp) tensor as one (B, K, L) strided view."""
    B, P = x.shape
    return x.view(B, P // (Hp * Wp), Hp * Wp).narrow(-1, m * Wp + m, _len(Hp, Wp, m))


def at(x: torch.Tensor, k: int, dr: int, dc: int, Hp: int, Wp: int, m: int) -> torch.Tensor:
    """Heading k's computed range of a flat (B, K Hp Wp) tensor shifted by (dr, dc): (B, L)."""
    return x.narrow(-1, (k * Hp + m + dr) * Wp + m + dc, _len(Hp, Wp, m))


def plane(e: torch.Tensor, dr: int, dc: int, Hp: int, Wp: int, m: int) -> torch.Tensor:
    """The computed range of one weight plane (B, Hp Wp) shifted by (dr, dc): (B, L)."""
    return e.narrow(-1, (m + dr) * Wp + m + dc, _len(Hp, Wp, m))


def _norms(y: torch.Tensor, pen: torch.Tensor):
    """Per map over (B, K, L): the divisor m (the maximum, 1 where it is 0) and min over states of
    y / m (``pen`` 0 on states, +inf elsewhere)."""
    mx = y.amax((1, 2))
    mx = torch.where(mx > 0, mx, torch.ones_like(mx))
    return mx, (y + pen).amin((1, 2)) / mx


def _head_norms(mx, mn):
    """:func:`_norms` from the per-heading maxima and minima the compiled kernels combine."""
    mx = torch.where(mx > 0, mx, torch.ones_like(mx))
    return mx, mn / mx


def _col(x: torch.Tensor) -> torch.Tensor:
    return x.view(-1, 1, 1)


def _fold(acc, v, op):
    return v if acc is None else op(acc, v)


# ---------------------------------------------------------------------- backward steps
def back_step_eager(zp, E, inv_m, pen, goal_block, gfac, out, geo: Geo, Hp: int, Wp: int, m: int):
    y = heads(out, Hp, Wp, m)
    for k, group in enumerate(geo[0]):
        yk = y[:, k]
        if not group:
            yk.zero_()
        for n, (i, ke, dr, dc) in enumerate(group):
            src, w = at(zp, ke, dr, dc, Hp, Wp, m), plane(E[i], 0, 0, Hp, Wp, m)
            if n == 0:
                torch.mul(src, w, out=yk)
            else:
                yk.addcmul_(src, w)
    y.mul_(_col(inv_m))
    if goal_block is not None:
        y.add_((heads(goal_block, Hp, Wp, m) * _col(gfac)).to(y.dtype))
    return _norms(y, heads(pen, Hp, Wp, m))


def _log_z(z, inv_m):
    return torch.log(torch.where(z > 0, z * inv_m, torch.ones_like(z)))


def absorb_eager(zp, o, inv_m, o_out, K: int, Hp: int, Wp: int, m: int):
    lz = _log_z(heads(zp, Hp, Wp, m), _col(inv_m))
    torch.add(heads(o, Hp, Wp, m), lz, out=heads(o_out, Hp, Wp, m))


def back_open_eager(
    zp, E, E_out, pen, goal_block, gfac, out, o, inv_m, o_out, geo: Geo, Hp: int, Wp: int, m: int
):
    """(``E_out``, ``out``, ``o_out``: the tensors themselves.)"""
    if o is not None:
        absorb_eager(zp, o, inv_m, o_out, len(geo[0]), Hp, Wp, m)
    z = heads(zp, Hp, Wp, m)
    rinv = torch.where(z > 0, z.reciprocal(), torch.zeros_like(z))
    y = heads(out, Hp, Wp, m)
    for k, group in enumerate(geo[0]):
        yk = y[:, k]
        if not group:
            yk.zero_()
        for n, (i, ke, dr, dc) in enumerate(group):
            e = plane(E_out[i], 0, 0, Hp, Wp, m)
            torch.mul(plane(E[i], 0, 0, Hp, Wp, m), at(zp, ke, dr, dc, Hp, Wp, m), out=e).mul_(rinv[:, k])
            if n == 0:
                yk.copy_(e)
            else:
                yk.add_(e)
    if goal_block is not None:
        y.add_((heads(goal_block, Hp, Wp, m) * _col(gfac)).to(y.dtype))
    mx, ratio = _norms(y, heads(pen, Hp, Wp, m))
    emin = torch.where(E_out > 0, E_out, float("inf")).amin(0).amin(-1)
    return mx, ratio, emin, E_out.amax(0).amax(-1)


# ---------------------------------------------------------------------- forward steps
def fwd_step_eager(qp, E, yn, scale, q_out, total, geo: Geo, Hp: int, Wp: int, m: int, opening: bool):
    q = heads(q_out, Hp, Wp, m)
    for ke, group in enumerate(geo[1]):
        qk = q[:, ke]
        if not group:
            qk.zero_()
        for n, (i, k, dr, dc) in enumerate(group):
            w, src = plane(E[i], -dr, -dc, Hp, Wp, m), at(qp, k, -dr, -dc, Hp, Wp, m)
            if n == 0:
                torch.mul(w, src, out=qk)
            else:
                qk.addcmul_(w, src)
    y = heads(yn, Hp, Wp, m)
    if opening:
        q.mul_(torch.where(y > 0, y.reciprocal(), torch.zeros_like(y)))
    else:
        q.mul_(_col(scale))
    heads(total, Hp, Wp, m).addcmul_(y, q)


def renew_back_eager(E, yt, E_out, geo: Geo, Hp: int, Wp: int, m: int):
    r = torch.where(yt > 0, yt.reciprocal(), torch.zeros_like(yt))
    for k, group in enumerate(geo[0]):
        y = at(yt, k, 0, 0, Hp, Wp, m)
        for i, ke, dr, dc in group:
            e = plane(E_out[i], 0, 0, Hp, Wp, m)
            torch.mul(plane(E[i], 0, 0, Hp, Wp, m), at(r, ke, dr, dc, Hp, Wp, m), out=e).mul_(y)


def action_mass_eager(qp, E, yn, scale, sa, geo: Geo, Hp: int, Wp: int, m: int, opening: bool):
    zr = (yn > 0).to(yn.dtype) if opening else yn * scale.unsqueeze(-1)
    for k, group in enumerate(geo[0]):
        q = at(qp, k, 0, 0, Hp, Wp, m)
        for i, ke, dr, dc in group:
            plane(sa[i], 0, 0, Hp, Wp, m).addcmul_(
                q * plane(E[i], 0, 0, Hp, Wp, m), at(zr, ke, dr, dc, Hp, Wp, m)
            )


# ---------------------------------------------------------------------- eager helpers (once per plan)
def weights_from_offsets(
    base: torch.Tensor, o: torch.Tensor, geo: Geo, Hp: int, Wp: int, m: int
) -> torch.Tensor:
    """E_i(s) = base_i(s) exp(o(end of i) - o(s)) as (M, B, Hp Wp) planes (zero pads) from flat
    padded float64 offsets ``o`` (B, K Hp Wp)."""
    E = torch.zeros_like(base)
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
    out = x.new_zeros((len(moves), B, Hp, Wp))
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


# ---------------------------------------------------------------------- compiled kernels per group of headings
#: Headings per compiled call: each call costs some 80 us of dynamo and wrapper overhead
#: (measured, one thread), a sixth of one heading's work at N = 128, B = 8; more headings per
#: graph make it longer to compile.
HEADS_PER_CALL = 1


# One compiled call computes the ranges of a group of consecutive headings, (B, G, L). The
# geometry comes in as Python ints (flat offsets into the (B, K Hp Wp) layout), dynamic
# (symbolic) in the compiled graph, so one compilation per kernel and group shape (moves per
# heading) serves every group, map size and primitive set: compile time does not grow with K
# (unrolling all 80 primitives of K = 16 into each graph took 1924 s to compile). Every loop is a
# contiguous 1-D range per map (vectorised). Every output tensor is written once per call, as one
# stacked range (two writes into one tensor in a graph made inductor copy the whole tensor for
# each: 50-300x slower, measured): ``out3`` etc. are (B, K, Hp Wp) views of the flat slices; the
# group's move planes are the consecutive run from plane i0 of ``E`` / ``E_out`` / ``sa``
# (M, B, Hp Wp), written as one block.
def _rows(y3, k0: int, G: int, e0: int, L: int):
    """The group's ranges of a (B, K, Hp Wp) view: (B, G, L)."""
    return y3.narrow(1, k0, G).narrow(2, e0, L)


def _sum_moves(zp, E, offs, j0, e0: int, L: int):
    """sum over one heading's moves (its planes from j0 in the group's block) of E z(end)."""
    y = None
    for n, off in enumerate(offs):
        v = E[j0 + n].narrow(-1, e0, L) * zp.narrow(-1, off, L)
        y = v if y is None else y + v
    return y


def back_group(zp, E, inv_m, pen3, goal3, gfac, out3, offs, k0: int, i0: int, e0: int, L: int):
    """:func:`back_step_eager` on headings k0 .. k0 + G - 1 (``offs``: per heading the end
    poses' flat offsets of its moves): Y_t into ``out3``; returns the group's (max, min over
    states) per map."""
    ys, j = [], i0
    for o in offs:
        ys.append(_sum_moves(zp, E, o, j, e0, L))
        j += len(o)
    G = len(offs)
    y = torch.stack(ys, 1) * inv_m.view(-1, 1, 1)
    if goal3 is not None:
        y = y + (_rows(goal3, k0, G, e0, L) * gfac.view(-1, 1, 1)).to(y.dtype)
    _rows(out3, k0, G, e0, L).copy_(y)
    return y.amax((1, 2)), (y + _rows(pen3, k0, G, e0, L)).amin((1, 2))


def open_group(zp, E, E_out, pen3, goal3, gfac, out3, offs, k0: int, i0: int, P: int, e0: int, L: int):
    """:func:`back_open_eager` on a group of headings (the offsets are absorbed apart): returns
    its (max, min over states, smallest nonzero and largest new weight) per map."""
    ys, es = [], []
    emax = emin = None
    for g, o in enumerate(offs):
        z = zp.narrow(-1, (k0 + g) * P + e0, L)
        rinv = torch.where(z > 0, 1.0 / z, torch.zeros_like(z))
        y = None
        for off in o:
            e = E[i0 + len(es)].narrow(-1, e0, L) * zp.narrow(-1, off, L) * rinv
            es.append(e)
            y = e if y is None else y + e
            emax = _fold(emax, e.amax(-1), torch.maximum)
            epos = torch.where(e > 0, e, torch.full_like(e, float("inf")))
            emin = _fold(emin, epos.amin(-1), torch.minimum)
        ys.append(y)
    G = len(offs)
    E_out.narrow(0, i0, len(es)).narrow(-1, e0, L).copy_(torch.stack(es))
    y = torch.stack(ys, 1)
    if goal3 is not None:
        y = y + (_rows(goal3, k0, G, e0, L) * gfac.view(-1, 1, 1)).to(y.dtype)
    _rows(out3, k0, G, e0, L).copy_(y)
    return y.amax((1, 2)), (y + _rows(pen3, k0, G, e0, L)).amin((1, 2)), emin, emax


def fwd_group(qp, E, yn3, scale, q3, total3, terms, k0: int, e0: int, L: int, opening: bool):
    """:func:`fwd_step_eager` on end headings k0 .. k0 + G - 1: per end heading the predecessor
    sum over the moves into it, ``terms`` = per end heading (plane i, its offset, the source
    pose's offset) per move; q_{t+1} into ``q3`` and total += Y_{t+1} q_{t+1}."""
    ps = []
    for tm in terms:
        p = None
        for n in range(0, len(tm), 3):
            v = E[tm[n]].narrow(-1, tm[n + 1], L) * qp.narrow(-1, tm[n + 2], L)
            p = v if p is None else p + v
        ps.append(p)
    G = len(terms)
    p = torch.stack(ps, 1)
    y = _rows(yn3, k0, G, e0, L)
    q = p * torch.where(y > 0, 1.0 / y, torch.zeros_like(y)) if opening else p * scale.view(-1, 1, 1)
    _rows(q3, k0, G, e0, L).copy_(q)
    t = _rows(total3, k0, G, e0, L)
    t.copy_(t + y * q)


def renew_group(E, yt, E_out, offs, k0: int, i0: int, P: int, e0: int, L: int):
    """:func:`renew_back_eager` on a group of headings: E_old_i = E_i Y_t(s) / Y_t(end of i)."""
    es = []
    for g, o in enumerate(offs):
        y = yt.narrow(-1, (k0 + g) * P + e0, L)
        for off in o:
            z = yt.narrow(-1, off, L)
            es.append(
                E[i0 + len(es)].narrow(-1, e0, L) * y * torch.where(z > 0, 1.0 / z, torch.zeros_like(z))
            )
    E_out.narrow(0, i0, len(es)).narrow(-1, e0, L).copy_(torch.stack(es))


def mass_group(qp, E, yn, scale, sa, offs, k0: int, i0: int, P: int, e0: int, L: int, opening: bool):
    """:func:`action_mass_eager` on a group of headings: sa_i += q_t(s) E_i(s) Z_{t+1}(end of i)."""
    ms = []
    for g, o in enumerate(offs):
        q = qp.narrow(-1, (k0 + g) * P + e0, L)
        for off in o:
            y = yn.narrow(-1, off, L)
            zr = (y > 0).to(y.dtype) if opening else y * scale.unsqueeze(-1)
            ms.append(q * E[i0 + len(ms)].narrow(-1, e0, L) * zr)
    s = sa.narrow(0, i0, len(ms)).narrow(-1, e0, L)
    s.copy_(s + torch.stack(ms))


def absorb_flat(zp, o, inv_m, o_out):
    """:func:`absorb_eager` over the whole flat layout (Y is 0 off the states, so the pads keep
    o = 0): one loop."""
    o_out.copy_(o + _log_z(zp, inv_m.unsqueeze(-1)).to(o.dtype))


class LatticeSteps:
    """The partition form's step kernels for one pose-lattice problem, compiled
    (``use_compiled``: one compiled call per group of headings, see above) or eager (one
    multiply-add per move over all headings), with the moves and the padded sizes bound: the same
    methods and arguments as :class:`~deep_irl.planning.grid_kernels.GridSteps` (plus
    :meth:`action_mass`), so the recursion and the forward pass drive both alike."""

    def __init__(self, geo: Geo, Hp: int, Wp: int, m: int, has_goals: bool, use_compiled: bool, mode) -> None:
        self.geo, self.Hp, self.Wp, self.m = geo, Hp, Wp, m
        self.compiled, self.has_goals, self.mode = use_compiled, has_goals, mode
        self.dims = (Hp, Wp, m)
        self.K = K = len(geo[0])
        self.P = Hp * Wp  # one heading's padded plane
        self.L = _len(Hp, Wp, m)
        self.e0 = m * Wp + m  # a heading's range within its plane (and a move plane's)
        plane_of = {}
        for k, group in enumerate(geo[0]):
            planes = [i for i, _, _, _ in group]
            if planes and planes != list(range(planes[0], planes[0] + len(planes))):
                raise ValueError(
                    "lattice_kernels: a heading's move planes must be consecutive (lattice_moves)"
                )
            plane_of[k] = (planes[0] if planes else None, len(planes))
        # groups of consecutive headings: (k0, first plane, per heading its moves' end offsets)
        self.groups = []
        self.end_groups = []  # (k0, per end heading (plane, plane offset, source offset) per move)
        for k0 in range(0, K, HEADS_PER_CALL):
            ks = range(k0, min(K, k0 + HEADS_PER_CALL))
            offs = tuple(tuple((ke * Hp + m + dr) * Wp + m + dc for _, ke, dr, dc in geo[0][k]) for k in ks)
            first = next((plane_of[k][0] for k in ks if plane_of[k][0] is not None), 0)
            self.groups.append((k0, first, offs))
            terms = tuple(
                tuple(
                    v
                    for i, k, dr, dc in geo[1][ke]
                    for v in (i, (m - dr) * Wp + m - dc, (k * Hp + m - dr) * Wp + m - dc)
                )
                for ke in ks
            )
            self.end_groups.append((k0, terms))
        # a heading no move starts from (or none ends in) runs eager: the compiled kernels need moves
        self.complete = all(all(o) for *_, o in self.groups) and all(all(t) for _, t in self.end_groups)

    def _kernel(self, fn, *variant):
        from deep_irl.planning import compiled as ck

        return ck.kernel((fn, fn), ("lattice-group", fn.__name__, *variant), True, self.mode)

    @staticmethod
    def _shape(offs) -> tuple[int, ...]:
        return tuple(len(o) for o in offs)

    def _3d(self, x):
        return None if x is None else x.view(x.shape[0], self.K, self.P)

    @property
    def _use(self) -> bool:
        return self.compiled and self.complete

    def back_step(self, zp, E, inv_m, pen, goal_block, gfac, out):
        if not self._use:
            return back_step_eager(zp, E, inv_m, pen, goal_block, gfac, out, self.geo, *self.dims)
        mx, mn = [], []
        pen3, goal3, out3 = self._3d(pen), self._3d(goal_block), self._3d(out)
        for k0, i0, offs in self.groups:
            fn = self._kernel(back_group, self._shape(offs), goal_block is None)
            a, b = fn(zp, E, inv_m, pen3, goal3, gfac, out3, offs, k0, i0, self.e0, self.L)
            mx.append(a)
            mn.append(b)
        return _head_norms(torch.stack(mx).amax(0), torch.stack(mn).amin(0))

    def absorb(self, zp, o, inv_m, o_out):
        if not self.compiled:
            return absorb_eager(zp, o, inv_m, o_out, self.K, *self.dims)
        self._kernel(absorb_flat)(zp, o, inv_m, o_out)

    def back_open(self, zp, E, E_out, pen, goal_block, gfac, out, o=None, inv_m=None, o_out=None):
        if not self._use:
            return back_open_eager(
                zp, E, E_out, pen, goal_block, gfac, out, o, inv_m, o_out, self.geo, *self.dims
            )
        if o is not None:  # the offsets first, in one pass of their own
            self.absorb(zp, o, inv_m, o_out)
        mx, mn, emin, emax = [], [], [], []
        pen3, goal3, out3 = self._3d(pen), self._3d(goal_block), self._3d(out)
        for k0, i0, offs in self.groups:
            fn = self._kernel(open_group, self._shape(offs), goal_block is None)
            a, b, c, d = fn(
                zp,
                E,
                E_out,
                pen3,
                goal3,
                gfac,
                out3,
                offs,
                k0,
                i0,
                self.P,
                self.e0,
                self.L,
            )
            mx.append(a)
            mn.append(b)
            emin.append(c)
            emax.append(d)
        mx, ratio = _head_norms(torch.stack(mx).amax(0), torch.stack(mn).amin(0))
        return mx, ratio, torch.stack(emin).amin(0), torch.stack(emax).amax(0)

    def fwd_step(self, qp, E, yn, scale, q_out, total, opening: bool):
        if not self._use:
            return fwd_step_eager(qp, E, yn, scale, q_out, total, self.geo, *self.dims, opening)
        yn3, q3, total3 = self._3d(yn), self._3d(q_out), self._3d(total)
        for k0, terms in self.end_groups:
            fn = self._kernel(fwd_group, tuple(len(t) for t in terms), opening)
            fn(qp, E, yn3, scale, q3, total3, terms, k0, self.e0, self.L, opening)

    def renew_back(self, E, yt, E_out):
        if not self._use:
            return renew_back_eager(E, yt, E_out, self.geo, *self.dims)
        for k0, i0, offs in self.groups:
            fn = self._kernel(renew_group, self._shape(offs))
            fn(E, yt, E_out, offs, k0, i0, self.P, self.e0, self.L)

    def action_mass(self, qp, E, yn, scale, sa, opening: bool):
        if not self._use:
            return action_mass_eager(qp, E, yn, scale, sa, self.geo, *self.dims, opening)
        for k0, i0, offs in self.groups:
            fn = self._kernel(mass_group, self._shape(offs), opening)
            fn(
                qp,
                E,
                yn,
                scale,
                sa,
                offs,
                k0,
                i0,
                self.P,
                self.e0,
                self.L,
                opening,
            )
