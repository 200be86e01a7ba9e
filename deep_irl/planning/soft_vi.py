"""Soft (MaxEnt) value iteration in log space, batched over maps, finite-horizon or discounted.

    Q_t(s, a) = r(s, a) + gamma * E[V_{t+1}(s') | s, a]
    V_t(s)    = log sum_{a available} exp Q_t(s, a)          (non-terminal s)
    V_t(g)    = r(g)                                           (terminal g: arrival reward, no action)
    pi_t(a|s) = exp(Q_t(s, a) - V_t(s))

Finite horizon T: V_T = 0, trajectories hold T states s_0..s_{T-1}, the policy is non-stationary
and ``values`` is (T + 1, B, *state). Discounted: the fixed point V = T(V), ``values`` is
(B, *state). A state reward is collected at every visited state, the start included; a
state-action reward r(s, a) when a is taken in s (so never in a terminal state).

The log-space recursion uses logsumexp and never overflows. A faster partition-function form
(:mod:`deep_irl.planning.partition`) serves deterministic finite-horizon grids when no autograd
graph is needed, and falls back here when float range would make it wrong.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Literal

import torch

from deep_irl.mdp import GridMDP, TabularMDP
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.checks import check_reward

MDPLike = GridMDP | TabularMDP
Method = Literal["auto", "log", "partition"]


class ConvergenceWarning(RuntimeWarning):
    """Discounted soft value iteration stopped at ``max_iter`` before reaching ``tol``."""


class SoftPlan:
    """The result of soft value iteration.

    Attributes:
        mdp: the MDP planned on.
        reward: (B, *state) state reward or (B, A, *state) state-action reward, as given (zeroed
            off the states).
        horizon: T for a finite horizon, None when discounted.
        gamma: the discount.
        values: (T + 1, B, *state) for a finite horizon (``values[T] == 0``), else (B, *state).
            Impassable cells hold 0. (Partition-form plans compute it on first access.)
        iterations: backups performed (T for a finite horizon).
        residual: last sup-norm change of V (discounted; 0 for a finite horizon).
        converged: residual <= tol (always True for a finite horizon).
        method: ``"log"`` or ``"partition"`` (which recursion produced the values).
    """

    def __init__(
        self,
        mdp: MDPLike,
        reward: torch.Tensor,
        horizon: int | None,
        gamma: float,
        values: torch.Tensor | None,
        iterations: int,
        residual: float = 0.0,
        converged: bool = True,
        method: str = "log",
        step_values: Callable[[int], torch.Tensor] | None = None,
        extras: dict | None = None,
        centred: torch.Tensor | None = None,
        offset: torch.Tensor | None = None,
    ) -> None:
        self.mdp = mdp
        self.reward = reward
        self.horizon = horizon
        self.gamma = gamma
        self._values = values
        self._step_values = step_values
        self._centred = centred
        self._offset = offset
        if centred is not None:
            self._step_values = self._from_centred
        self.iterations = iterations
        self.residual = residual
        self.converged = converged
        self.method = method
        self.extras = extras if extras is not None else {}

    def __repr__(self) -> str:
        return (
            f"SoftPlan(method={self.method!r}, horizon={self.horizon}, gamma={self.gamma}, "
            f"batch={self.mdp.batch_size}, iterations={self.iterations}, residual={self.residual:.3g}, "
            f"converged={self.converged})"
        )

    @property
    def values(self) -> torch.Tensor:
        if self._values is None:
            self._values = torch.stack([self._step_values(t) for t in range(self.horizon + 1)])
        return self._values

    def _from_centred(self, t: int) -> torch.Tensor:
        off = self._offset[t].to(self._centred.dtype).view(-1, *([1] * len(self.mdp.state_shape)))
        v = self._centred[t]
        # The kernels' finite stand-in for -inf (reach_goal: the goal is out of reach) shows as -inf.
        v = (v + off).masked_fill(v <= 0.5 * gk.NEG, float("-inf"))
        return v.masked_fill(~self.mdp.state_mask, 0.0)

    def centred_values(self, t: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(v_t, c_t) with V_t = v_t + c_t: c_t (B,) float64 a per-map offset, v_t small.

        Policies and visitations use v_t (softmax is shift-invariant) to keep float32 precise.
        """
        if self._centred is not None:
            return self._centred[t], self._offset[t]
        v = self.state_values(t)
        return v, torch.zeros(v.shape[0], dtype=torch.float64, device=v.device)

    @property
    def state_action_reward(self) -> bool:
        return self.reward.ndim == len(self.mdp.state_shape) + 2

    def state_values(self, t: int | None = None) -> torch.Tensor:
        """V_t (finite horizon) or V (discounted), (B, *state)."""
        if self.horizon is None:
            return self.values
        if not 0 <= t <= self.horizon:
            raise IndexError(f"time step {t} outside 0..{self.horizon}")
        if self._values is None:
            return self._step_values(t)
        return self._values[t]

    def next_values(self, t: int | None = None) -> torch.Tensor:
        """V_{t+1} (finite horizon) or V (discounted), (B, *state)."""
        if self.horizon is None:
            return self.values
        if not 0 <= t < self.horizon:
            raise IndexError(f"time step {t} outside 0..{self.horizon - 1}")
        return self.state_values(t + 1)

    def q_values(self, t: int | None = None) -> torch.Tensor:
        """Q_t (B, A, *state), -inf for actions that cannot be chosen."""
        return q_values(self.mdp, self.reward, self.next_values(t), self.gamma)

    def log_policy(self, t: int | None = None) -> torch.Tensor:
        """log pi_t(a | s) as (B, A, *state), recomputed from the stored values (never stored).

        Rows of impassable and terminal cells hold a dummy ``log pi(0|s) = 0``.
        """
        if self.horizon is None:
            nxt = self.values
        else:
            if not 0 <= t < self.horizon:
                raise IndexError(f"time step {t} outside 0..{self.horizon - 1}")
            nxt = self.centred_values(t + 1)[0]  # softmax ignores the per-map offset
        q = q_values(self.mdp, self.reward, nxt, self.gamma)
        return q - torch.logsumexp(q, 1, keepdim=True)

    def policy(self, t: int | None = None) -> torch.Tensor:
        """pi_t(a | s) as (B, A, *state)."""
        return self.log_policy(t).exp()


def normalize_reward(mdp: MDPLike, reward: torch.Tensor) -> torch.Tensor:
    """Check a reward's shape against the MDP; add the batch dimension to an unbatched state reward."""
    reward = torch.as_tensor(reward)
    if not reward.is_floating_point():
        raise TypeError(f"reward must be a floating-point tensor, got {reward.dtype}")
    S = mdp.state_shape
    B, A = mdp.batch_size, mdp.n_actions
    if reward.shape == S and B == 1:
        reward = reward.unsqueeze(0)
    if reward.shape not in ((B, *S), (B, A, *S)):
        raise ValueError(
            f"reward must be (B, *state) = {(B, *S)} or (B, A, *state) = {(B, A, *S)}; "
            f"got {tuple(reward.shape)}"
        )
    if reward.device != mdp.device:
        raise ValueError(f"reward is on {reward.device} but the MDP is on {mdp.device}")
    mask = mdp.state_mask if reward.ndim == len(S) + 1 else mdp.state_mask.unsqueeze(1)
    # Rewards outside the map (padding, walls) never count; zero them so that NaN or inf there
    # cannot reach the recursion or its gradient.
    return reward.masked_fill(~mask, 0.0)


def terminal_reward(mdp: MDPLike, reward: torch.Tensor) -> torch.Tensor:
    """What a terminal state collects on arrival: its state reward (0 for state-action rewards)."""
    if reward.ndim == len(mdp.state_shape) + 1:
        return reward
    return torch.zeros_like(reward[:, 0])


def q_values(mdp: MDPLike, reward: torch.Tensor, next_values: torch.Tensor, gamma: float) -> torch.Tensor:
    """Q(s, a) = r(s, a) + gamma E[V'(s')] as (B, A, *state); -inf where a cannot be chosen."""
    ev = mdp.expect(next_values)
    if gamma != 1.0:
        ev = gamma * ev
    r = reward.unsqueeze(1) if reward.ndim == len(mdp.state_shape) + 1 else reward
    return (ev + r).masked_fill(~mdp.choice_mask, float("-inf"))


def soft_backup(
    mdp: MDPLike,
    reward: torch.Tensor,
    next_values: torch.Tensor,
    gamma: float,
    terminal_shift: torch.Tensor | float = 0.0,
) -> torch.Tensor:
    """One soft Bellman backup V = T(V'): (B, *state) -> (B, *state).

    ``terminal_shift`` is subtracted from terminal values (used when V' is centred, V' = V - c,
    so that T(V') = T(V) - gamma * c holds at terminal states too).
    """
    if reward.ndim == len(mdp.state_shape) + 1:
        # State reward: log sum_a exp(r + x_a) = r + log sum_a exp(x_a) saves an (A, S) add.
        ev = mdp.expect(next_values)
        if gamma != 1.0:
            ev = gamma * ev
        v = reward + torch.logsumexp(ev.masked_fill(~mdp.choice_mask, float("-inf")), 1)
    else:
        v = torch.logsumexp(q_values(mdp, reward, next_values, gamma), 1)
    v = torch.where(mdp.terminal, terminal_reward(mdp, reward) - terminal_shift, v)
    return v.masked_fill(~mdp.state_mask, 0.0)


def soft_value_iteration(
    mdp: MDPLike,
    reward: torch.Tensor,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    tol: float = 1e-8,
    max_iter: int = 100_000,
    method: Method = "auto",
    compile: bool = False,
    reach_goal: bool = False,
) -> SoftPlan:
    """Soft value iteration; returns a :class:`SoftPlan` (values, log-policy on demand, iterations).

    Args:
        mdp: a :class:`~deep_irl.mdp.GridMDP` or :class:`~deep_irl.mdp.TabularMDP`.
        reward: (B, *state) state reward or (B, A, *state) state-action reward.
        horizon: number of states per trajectory T (finite horizon); None for discounted.
        gamma: discount; default 1.0 with a horizon, required (< 1) without.
        tol, max_iter: discounted stopping rule on the sup-norm change of V. A warning
            (:class:`ConvergenceWarning`) says when ``max_iter`` ran out first.
        method: ``"log"`` (log space, differentiable by autograd), ``"partition"`` (the
            rescaled partition-function form; deterministic finite-horizon grids with a state
            reward, falls back to log space if the float range is exceeded) or ``"auto"``
            (partition when it applies and no gradient is being recorded, else log).
        compile: run the per-step kernels through ``torch.compile`` (worth it for large maps;
            the first call per shape pays a warm-up of seconds).
        reach_goal: finite horizon only: trajectories must reach a terminal state by step T - 1
            (V_T = -inf instead of 0), i.e. the MaxEnt distribution over goal-reaching paths of
            goal-directed navigation (Ziebart et al. 2008). Needs terminal states.

    Raises :class:`~deep_irl.planning.checks.RewardError` for a NaN/inf reward on a state the
    planner uses (:mod:`deep_irl.planning.checks`).
    """
    reward = normalize_reward(mdp, reward)
    check_reward(mdp, reward)
    if horizon is not None:
        horizon = int(horizon)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        gamma = 1.0 if gamma is None else float(gamma)
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1] with a finite horizon, got {gamma}")
    else:
        if gamma is None or not 0.0 <= float(gamma) < 1.0:
            raise ValueError(f"discounted planning (horizon=None) needs gamma in [0, 1), got {gamma}")
        gamma = float(gamma)
    if method not in ("auto", "log", "partition"):
        raise ValueError(f"method must be 'auto', 'log' or 'partition', got {method!r}")
    if reach_goal:
        if horizon is None:
            raise ValueError("reach_goal needs a finite horizon")
        if not bool(mdp.terminal.any()):
            raise ValueError("reach_goal needs terminal (goal) states in the MDP")
        if method == "partition":
            raise ValueError(
                "method='partition' does not apply with reach_goal (Z is 0 off the goals' reach)"
            )
        method = "log"

    if method != "log":
        from deep_irl.planning import partition

        ok, why = partition.applicable(mdp, reward, horizon, gamma)
        if method == "partition" and not ok:
            raise ValueError(f"method='partition' does not apply here: {why}")
        if ok and not (torch.is_grad_enabled() and reward.requires_grad):
            plan, in_range = partition.plan(mdp, reward, horizon, compile=compile)
            if plan is not None:
                if not bool(in_range.all()):
                    # Maps out of float range are replanned alone: in float64 partition form when
                    # that covers them (range e^-700 instead of e^-70) and they are few (it stores
                    # twice the bytes per map), else in log space.
                    failed = (~in_range).nonzero().squeeze(1)
                    sub_mdp = mdp.select(failed)
                    sub = None
                    if reward.dtype == torch.float32 and 4 * failed.numel() <= mdp.batch_size:
                        sub, sub_ok = partition.plan(
                            sub_mdp, reward[failed].double(), horizon, compile=compile
                        )
                        if sub is not None and not bool(sub_ok.all()):
                            sub = None
                    if sub is None:
                        sub = soft_value_iteration(
                            sub_mdp, reward[failed], horizon=horizon, method="log", compile=compile
                        )
                    _attach_fallback(plan, failed, sub)
                return plan
            # No map in range: the log-space recursion below is always right.

    step = _backup_fn(mdp, reward, gamma, compile)
    if horizon is not None:
        return _finite_log_plan(mdp, reward, horizon, gamma, step, compile, reach_goal)

    v = reward.new_zeros((reward.shape[0], *mdp.state_shape))
    residual = float("inf")
    it = 0
    # The change of V cannot fall below the rounding of V itself: stop at a few ulps of max |V|
    # when ``tol`` is finer than the dtype resolves (float32 with tol 1e-8 would spin to max_iter).
    eps = 4.0 * torch.finfo(reward.dtype).eps
    stop = tol
    while it < max_iter:
        new = step(v)
        it += 1
        diff = (new - v).detach()
        residual = float(diff.abs().max()) if new.numel() else 0.0
        finite = new.detach()[torch.isfinite(new.detach())]
        stop = max(tol, eps * float(finite.abs().max())) if finite.numel() else tol
        v = new
        if residual <= stop:
            break
    converged = residual <= stop
    if not converged:
        warnings.warn(
            f"soft value iteration did not converge: residual {residual:.3g} > tol {stop:.3g} "
            f"after {it} iterations (gamma={gamma}); raise max_iter or tol",
            ConvergenceWarning,
            stacklevel=2,
        )
    return SoftPlan(mdp, reward, None, gamma, v, iterations=it, residual=residual, converged=converged)


def _attach_fallback(plan: SoftPlan, failed: torch.Tensor, sub: SoftPlan) -> None:
    """Make ``plan`` report ``sub``'s values (and visitations) for the maps ``failed``."""
    plan.extras["fallback"] = (failed, sub)
    step_values = plan._step_values

    def merged(t: int) -> torch.Tensor:
        v = step_values(t)
        v[failed] = sub.state_values(t).to(v.dtype)
        return v

    plan._step_values = merged


def _finite_log_plan(mdp, reward, horizon, gamma, step, compile, reach_goal=False) -> SoftPlan:
    """Backward recursion on *centred* values: V_t = v_t + c_t with c_t the per-map maximum.

    V_t grows like t * log(A) with the horizon; in float32 a policy computed from such large
    numbers loses ~|V| * 1e-7 of relative precision per step. The centred v_t stay within the
    map's spread, the offsets c_t are kept in float64, and softmax is shift-invariant.
    """
    B = reward.shape[0]
    fused = uses_grid_kernels(mdp, reward, gamma)
    off_state = gk.NEG if fused else float("-inf")
    v = reward.new_zeros((B, *mdp.state_shape))
    if reach_goal:
        v = torch.full_like(v, gk.NEG)  # no trajectory may still be running after step T - 1
    elif fused:
        v = v.masked_fill(~mdp.state_mask, gk.NEG)  # the fused kernel's convention
    # Without a graph to keep, write each step into one preallocated (T + 1, B, *state) tensor
    # (a list + stack would hold two copies at the peak).
    graph = torch.is_grad_enabled() and reward.requires_grad
    centred: list[torch.Tensor] = [v]
    centred_t = None if graph else v.new_empty((horizon + 1, *v.shape))
    if centred_t is not None:
        centred_t[horizon] = v
    offset = torch.zeros(horizon + 1, B, dtype=torch.float64, device=reward.device)
    bshape = (B, *([1] * len(mdp.state_shape)))
    for t in range(horizon - 1, -1, -1):
        shift = (gamma * offset[t + 1]).to(reward.dtype).view(bshape)
        y = step(v, shift)  # = V_t - gamma * c_{t+1}
        with torch.no_grad():
            c = y.masked_fill(~mdp.state_mask, off_state).reshape(B, -1).amax(1)
            c = torch.where(c > 0.5 * gk.NEG, c, torch.zeros_like(c))
        v = y - c.view(bshape)
        offset[t] = gamma * offset[t + 1] + c.to(torch.float64)
        if centred_t is None:
            centred.append(v)
        else:
            centred_t[t] = v
    if centred_t is None:
        centred_t = torch.stack(centred[::-1], 0)
    if fused:
        centred_t = (
            centred_t.masked_fill_(~mdp.state_mask, 0.0)
            if not graph
            else centred_t.masked_fill(~mdp.state_mask, 0.0)
        )
    out = SoftPlan(
        mdp, reward, horizon, gamma, None, iterations=horizon, method="log", centred=centred_t, offset=offset
    )
    out.extras["compile"] = compile
    out.extras["reach_goal"] = reach_goal
    return out


def uses_grid_kernels(mdp: MDPLike, reward: torch.Tensor, gamma: float) -> bool:
    """Deterministic grids with a state reward and gamma = 1 use the fused stencil kernels."""
    return (
        isinstance(mdp, GridMDP)
        and mdp.deterministic
        and reward.ndim == len(mdp.state_shape) + 1
        and gamma == 1.0
    )


def _backup_fn(mdp: MDPLike, reward: torch.Tensor, gamma: float, compile: bool):
    """V_{t+1} -> V_t for this problem: the fused grid kernel where it applies, else the generic one."""
    if uses_grid_kernels(mdp, reward, gamma):
        st = gk.stencil(mdp, reward.dtype)
        fn = gk.maybe_compiled(gk.log_value_step, compile)
        return lambda v, shift=0.0: fn(
            v, reward, shift, mdp.state_mask, mdp.terminal, st.moves, st.log_corner, st.log_stay_weight
        )
    fn = gk.maybe_compiled(soft_backup, compile)
    return lambda v, shift=0.0: fn(mdp, reward, v, gamma, shift)
