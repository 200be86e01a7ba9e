"""Expected state (and state-action) visitations of the soft-optimal policy: a forward pass.

    d_0 = start,   d_{t+1}(s') = gamma * sum_{s non-terminal, a} d_t(s) pi_t(a|s) P(s'|s, a)
    D = sum_{t<T} d_t   (finite horizon)      D = sum_t d_t   (discounted, d_t carries gamma^t)

Mass that reaches a terminal state is counted there once and leaves. Start mass may enter at a
later step (:class:`Starts` ``time``): a demonstration of L states planned with horizon T starts at
step T - L, so it sees exactly its own horizon. The policy is recomputed per step from the stored
values, so memory stays O(T * B * S).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.soft_vi import MDPLike, SoftPlan, uses_grid_kernels


@dataclass
class Starts:
    """Start mass as sparse entries: ``weight`` enters map ``batch`` at flat ``state``, step ``time``."""

    batch: torch.Tensor
    state: torch.Tensor
    weight: torch.Tensor
    time: torch.Tensor

    @classmethod
    def from_dense(cls, start: torch.Tensor) -> Starts:
        """All mass of a dense (B, *state) start distribution enters at step 0."""
        flat = start.reshape(start.shape[0], -1)
        b, s = flat.nonzero(as_tuple=True)
        return cls(b, s, flat[b, s], torch.zeros_like(b))

    def to_dense(self, mdp: MDPLike, dtype: torch.dtype, time: int | None = None) -> torch.Tensor:
        """The mass entering at step ``time`` (all steps when None) as (B, *state)."""
        out = torch.zeros(mdp.batch_size, mdp.n_states, dtype=dtype, device=mdp.device)
        keep = slice(None) if time is None else self.time == time
        out.index_put_((self.batch[keep], self.state[keep]), self.weight[keep].to(dtype), accumulate=True)
        return out.view(mdp.batch_size, *mdp.state_shape)

    def check(self, mdp: MDPLike, horizon: int | None) -> None:
        """Clear errors for start mass off the map, on impassable states, negative or non-finite."""
        if self.batch.numel() == 0:
            return
        if bool((self.weight < 0).any()) or not bool(torch.isfinite(self.weight).all()):
            raise ValueError("start distribution must be finite and non-negative")
        if int(self.batch.min()) < 0 or int(self.batch.max()) >= mdp.batch_size:
            raise ValueError(f"start mass names a map outside 0..{mdp.batch_size - 1}")
        if int(self.state.min()) < 0 or int(self.state.max()) >= mdp.n_states:
            raise ValueError(f"start mass names a state outside 0..{mdp.n_states - 1}")
        ok = mdp.state_mask.reshape(mdp.batch_size, -1)[self.batch, self.state] | (self.weight == 0)
        if not bool(ok.all()):
            i = int((~ok).nonzero()[0])
            raise ValueError(
                f"start mass on map {int(self.batch[i])} lies on impassable state "
                f"{int(self.state[i])}; starts must be passable cells"
            )
        if horizon is None:
            if bool((self.time != 0).any()):
                raise ValueError("discounted planning takes start mass at step 0 only")
        elif int(self.time.min()) < 0 or int(self.time.max()) >= horizon:
            raise ValueError(f"start step outside 0..{horizon - 1} for horizon {horizon}")


def as_starts(start: torch.Tensor | Starts, mdp: MDPLike) -> Starts:
    """Accept a dense (B, *state) start distribution or :class:`Starts`."""
    if isinstance(start, Starts):
        return start
    start = torch.as_tensor(start, device=mdp.device)
    if start.shape == mdp.state_shape and mdp.batch_size == 1:
        start = start.unsqueeze(0)
    if start.shape != (mdp.batch_size, *mdp.state_shape):
        raise ValueError(
            f"start must be (B, *state) = {(mdp.batch_size, *mdp.state_shape)}, got {tuple(start.shape)}"
        )
    return Starts.from_dense(start)


def log_partition(plan: SoftPlan, start: torch.Tensor | Starts) -> torch.Tensor:
    """log Z per map, (B,): sum over start entries of weight * V_{time}(state)."""
    starts = as_starts(start, plan.mdp)
    B = plan.mdp.batch_size
    out = torch.zeros(B, dtype=plan.reward.dtype, device=plan.reward.device)
    if plan.horizon is None:
        v = plan.values.reshape(B, -1)[starts.batch, starts.state]
        return out.index_add(0, starts.batch, starts.weight.to(v.dtype) * v)
    for t in torch.unique(starts.time).tolist():
        keep = starts.time == t
        v = plan.state_values(t).reshape(B, -1)[starts.batch[keep], starts.state[keep]]
        out = out.index_add(0, starts.batch[keep], starts.weight[keep].to(v.dtype) * v)
    return out


def expected_visitation(
    mdp: MDPLike,
    plan: SoftPlan,
    start: torch.Tensor | Starts,
    *,
    per_action: bool = False,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    compile: bool = False,
) -> torch.Tensor:
    """Expected visitations D of the plan's policy from ``start``.

    Returns (B, *state), or (B, A, *state) state-action visitations with ``per_action``
    (D(s, a) = sum_t d_t(s) pi_t(a|s); terminal states take no action, so their rows are 0).
    Discounted: iterates until the remaining mass is below ``tol`` (or ``max_iter``).
    ``compile`` runs the fused grid step through torch.compile (partition plans remember theirs).
    """
    if plan.mdp is not mdp:
        raise ValueError("expected_visitation: the plan was made for another MDP object")
    starts = as_starts(start, mdp)
    starts.check(mdp, plan.horizon)
    if plan.method == "partition":
        from deep_irl.planning import partition

        return partition.visitation(plan, starts, per_action=per_action)

    dtype = plan.reward.dtype
    if plan.horizon is None:
        return policy_visitation(
            mdp,
            lambda t: plan.policy(),
            starts,
            None,
            plan.gamma,
            per_action=per_action,
            tol=tol,
            max_iter=max_iter,
        )
    T = plan.horizon
    if per_action or not uses_grid_kernels(mdp, plan.reward, plan.gamma):
        return policy_visitation(mdp, plan.policy, starts, T, plan.gamma, per_action=per_action)
    st = gk.stencil(mdp, dtype)
    visit_step = gk.maybe_compiled(gk.log_visit_step, compile or plan.extras.get("compile", False))
    live = (mdp.state_mask & ~mdp.terminal).to(dtype)
    times = torch.unique(starts.time).tolist()
    d = starts.to_dense(mdp, dtype, time=0)
    total = torch.zeros_like(d)
    for t in range(T):
        if t > 0 and t in times:
            d = d + starts.to_dense(mdp, dtype, time=t)
        total = total + d
        if t == T - 1:
            break
        v_t, c_t = plan.centred_values(t)
        v_next, c_next = plan.centred_values(t + 1)
        shift = (c_next - c_t).to(dtype).view(-1, 1, 1)
        d = visit_step(
            d,
            v_t,
            v_next + shift,
            plan.reward,
            live,
            mdp.state_mask,
            st.moves,
            st.log_corner_rev,
            st.log_stay_weight,
        )
    return total


def policy_visitation(
    mdp: MDPLike,
    policy: Callable[[int | None], torch.Tensor],
    start: torch.Tensor | Starts,
    horizon: int | None,
    gamma: float = 1.0,
    *,
    per_action: bool = False,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Visitations of any policy: ``policy(t)`` gives pi_t(a|s) as (B, A, *state) (t is None
    for a stationary policy when ``horizon`` is None). Same conventions as
    :func:`expected_visitation` (terminal mass counted once, start entries at their step)."""
    starts = as_starts(start, mdp)
    starts.check(mdp, horizon)
    first = policy(0 if horizon is not None else None)
    dtype = dtype or first.dtype
    live = (mdp.state_mask & ~mdp.terminal).to(dtype)
    d = starts.to_dense(mdp, dtype, time=0)
    total = torch.zeros_like(d)
    total_sa = None
    if horizon is None:
        pi = first
        for _ in range(max_iter):
            total = total + d
            m = (d * live).unsqueeze(1) * pi
            total_sa = m if total_sa is None else total_sa + m
            d = gamma * mdp.push(m)
            if float(d.sum()) <= tol:
                break
        return total_sa if per_action else total
    times = torch.unique(starts.time).tolist()
    for t in range(horizon):
        if t > 0 and t in times:
            d = d + starts.to_dense(mdp, dtype, time=t)
        total = total + d
        if t == horizon - 1 and not per_action:
            break
        m = (d * live).unsqueeze(1) * (first if t == 0 else policy(t))
        if per_action:
            total_sa = m if total_sa is None else total_sa + m
        if t < horizon - 1:
            d = mdp.push(m)
            if gamma != 1.0:
                d = gamma * d
    return total_sa if per_action else total
