"""Soft value iteration in log space: always right, differentiable by autograd.

    V_t(s) = log sum_{a available} exp Q_t(s, a),   V_t(g) = r(g),   V_T = 0 (or -inf: reach_goal)

Finite horizon: the backward recursion runs on *centred* values V_t = v_t + c_t with c_t the
per-map maximum kept in float64 (V_t grows like t log A; a float32 policy computed from such
large numbers would lose ~|V| 1e-7 per step; softmax is shift-invariant). Discounted: the fixed
point V = T(V) (:func:`~deep_irl.planning.fixed_point.fixed_point`). Deterministic grids with a
state reward and gamma = 1 use the fused stencil kernels of :mod:`deep_irl.planning.grid_kernels`.

Memory (:mod:`deep_irl.planning.checkpoints`): without an autograd graph and within a budget
``memory_gb``, a finite-horizon plan keeps every k-th centred slice (and every step's offset,
(T + 1, B)); the forward pass recomputes one segment at a time from the checkpoint at its end,
with the same steps, so the values are the stored recursion's exactly. ``probes`` are V_t at
given points, recorded by the backward pass.
"""

from __future__ import annotations

import torch

from deep_irl.mdp import GridMDP
from deep_irl.planning import grid_kernels as gk
from deep_irl.planning.bellman import MDPLike, is_state_reward, soft_backup
from deep_irl.planning.checkpoints import SegmentCache, checkpoint_stride, checkpoint_times
from deep_irl.planning.fixed_point import fixed_point
from deep_irl.planning.forward import forward, policy_step
from deep_irl.planning.plan import SoftPlan
from deep_irl.planning.starts import Probes, Starts


def uses_grid_kernels(mdp: MDPLike, reward: torch.Tensor, gamma: float) -> bool:
    """Deterministic grids with a state reward and gamma = 1 use the fused stencil kernels."""
    return isinstance(mdp, GridMDP) and mdp.deterministic and is_state_reward(mdp, reward) and gamma == 1.0


class LogPlan(SoftPlan):
    """A log-space plan.

    Attributes (besides :class:`SoftPlan`'s):
        centred: (T + 1, B, *state) the centred values v_t (finite horizon, every slice kept),
            else None (discounted, or a memory budget: ``centred_values(t)`` recomputes them).
        offset: (T + 1, B) float64 per-map offsets c_t, V_t = v_t + c_t (finite horizon), else None.
        reach_goal: trajectories must end in a terminal state (V_T = -inf).
    """

    method = "log"

    def __init__(
        self,
        mdp: MDPLike,
        reward: torch.Tensor,
        horizon: int | None,
        gamma: float,
        iterations: int,
        *,
        values: torch.Tensor | None = None,
        centred: torch.Tensor | None = None,
        offset: torch.Tensor | None = None,
        residual: float = 0.0,
        converged: bool = True,
        compile: bool = False,
        reach_goal: bool = False,
    ) -> None:
        super().__init__(mdp, reward, horizon, gamma, iterations, residual, converged, compile)
        self._values = values
        self.centred = centred
        self.offset = offset
        self.reach_goal = reach_goal
        self._segments: SegmentCache | None = None  # set by plan_finite under a memory budget

    def _centred(self, t: int) -> torch.Tensor:
        if self.centred is not None:
            return self.centred[t]
        return self._segments.get(t)[t]

    def _step_values(self, t: int) -> torch.Tensor:
        v = self._centred(t)
        off = self.offset[t].to(v.dtype).view(-1, *([1] * len(self.mdp.state_shape)))
        # The kernels' finite stand-in for -inf (reach_goal: the goal is out of reach) shows as -inf.
        v = (v + off).masked_fill(v <= 0.5 * gk.NEG, float("-inf"))
        return v.masked_fill(~self.mdp.state_mask, 0.0)

    def centred_values(self, t: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        if self.horizon is None:
            return super().centred_values(t)
        return self._centred(t), self.offset[t]

    def visitation(
        self, starts: Starts, per_action: bool = False, *, tol=1e-10, max_iter=100_000, compile=False
    ):
        mdp, dtype, T = self.mdp, self.reward.dtype, self.horizon
        # The fused grid pass works in log space (non-negative mass); signed masses (a likelihood
        # gradient's) take the generic pass, which is linear.
        signed = bool((starts.weight < 0).any())
        if T is None or per_action or signed or not uses_grid_kernels(mdp, self.reward, self.gamma):
            pol = self.policy if T is not None else _once(self.policy)
            step = policy_step(mdp, pol, dtype, self.gamma)
            return forward(mdp, starts, dtype, T, step, per_action=per_action, tol=tol, max_iter=max_iter)
        st = gk.stencil(mdp, dtype)
        visit_step = gk.maybe_compiled(gk.log_visit_step, compile or self.compile)
        live = (mdp.state_mask & ~mdp.terminal).to(dtype)

        def step(t, d, need_next):
            v_t, c_t = self.centred_values(t)
            v_next, c_next = self.centred_values(t + 1)
            shift = (c_next - c_t).to(dtype).view(-1, 1, 1)
            nxt = visit_step(
                d,
                v_t,
                v_next + shift,
                self.reward,
                live,
                mdp.state_mask,
                st.moves,
                st.log_corner_rev,
                st.log_stay_weight,
            )
            return nxt, None

        return forward(mdp, starts, dtype, T, step)


def _once(policy):
    """A stationary policy computed on first use and reused for every step."""
    memo: list[torch.Tensor] = []

    def pol(t):
        if not memo:
            memo.append(policy(t))
        return memo[0]

    return pol


def backup_fn(mdp: MDPLike, reward: torch.Tensor, gamma: float, compile: bool):
    """V_{t+1} -> V_t for this problem: the fused grid kernel where it applies, else the generic one.

    The returned function takes ``(v_next, terminal_shift=0.0)``.
    """
    if uses_grid_kernels(mdp, reward, gamma):
        st = gk.stencil(mdp, reward.dtype)
        fn = gk.maybe_compiled(gk.log_value_step, compile)
        return lambda v, shift=0.0: fn(
            v, reward, shift, mdp.state_mask, mdp.terminal, st.moves, st.log_corner, st.log_stay_weight
        )
    fn = gk.maybe_compiled(soft_backup, compile)
    return lambda v, shift=0.0: fn(mdp, reward, v, gamma, shift)


def plan_discounted(
    mdp: MDPLike, reward: torch.Tensor, gamma: float, *, tol: float, max_iter: int, compile: bool = False
) -> LogPlan:
    """The discounted fixed point V = T(V) from V = 0."""
    step = backup_fn(mdp, reward, gamma, compile)
    v0 = reward.new_zeros((reward.shape[0], *mdp.state_shape))
    v, it, residual, converged = fixed_point(
        step, v0, tol=tol, max_iter=max_iter, what="soft value iteration", gamma=gamma
    )
    return LogPlan(
        mdp, reward, None, gamma, it, values=v, residual=residual, converged=converged, compile=compile
    )


def plan_finite(
    mdp: MDPLike,
    reward: torch.Tensor,
    horizon: int,
    gamma: float,
    *,
    compile: bool = False,
    reach_goal: bool = False,
    memory_gb: float | None = None,
    probes: Probes | None = None,
) -> LogPlan:
    """Backward recursion on centred values: V_t = v_t + c_t with c_t the per-map maximum.

    ``memory_gb``: the budget for kept slices (module docstring; ignored while autograd records
    a graph, which keeps every step anyway); ``probes``: V_t to record (``plan.probed``).
    """
    step = backup_fn(mdp, reward, gamma, compile)
    B = reward.shape[0]
    fused = uses_grid_kernels(mdp, reward, gamma)
    off_state = gk.NEG if fused else float("-inf")
    v = reward.new_zeros((B, *mdp.state_shape))
    if reach_goal:
        v = torch.full_like(v, gk.NEG)  # no trajectory may still be running after step T - 1
    elif fused:
        v = v.masked_fill(~mdp.state_mask, gk.NEG)  # the fused kernel's convention
    graph = torch.is_grad_enabled() and reward.requires_grad
    slice_bytes = v.numel() * v.element_size()
    stride = None if graph else checkpoint_stride(horizon, slice_bytes, slice_bytes, memory_gb)
    offset = torch.zeros(horizon + 1, B, dtype=torch.float64, device=reward.device)
    centring = reward.new_zeros((horizon + 1, B))  # c_t - gamma c_{t+1} as applied (recomputations reuse it)
    bshape = (B, *([1] * len(mdp.state_shape)))
    shape = mdp.state_shape
    probed = None
    if probes is not None:
        probed = torch.full((len(probes),), float("-inf"), dtype=torch.float64, device=reward.device)

    def record(t: int, vt: torch.Tensor) -> None:
        idx = None if probes is None else probes.at(t)
        if idx is None:
            return
        b, s_ = probes.batch[idx], probes.state[idx]
        x = vt[(b, *torch.unravel_index(s_, shape))].to(torch.float64)
        probed[idx] = torch.where(x > 0.5 * gk.NEG, x, float("-inf"))  # (offsets added at the end)

    def backward(v: torch.Tensor, t_from: int, t_stop: int, keep, main: bool) -> None:
        """Steps t = t_from - 1 .. t_stop from v = v_{t_from}; ``keep(t, v_t)`` sees each slice."""
        for t in range(t_from - 1, t_stop - 1, -1):
            shift = (gamma * offset[t + 1]).to(reward.dtype).view(bshape)
            y = step(v, shift)  # = V_t - gamma * c_{t+1}
            if main:
                with torch.no_grad():
                    c = y.masked_fill(~mdp.state_mask, off_state).reshape(B, -1).amax(1)
                    c = torch.where(c > 0.5 * gk.NEG, c, torch.zeros_like(c))
                offset[t] = gamma * offset[t + 1] + c.to(torch.float64)
                centring[t] = c
            else:
                c = centring[t]
            v = y - c.view(bshape)
            keep(t, v)

    def masked(v: torch.Tensor) -> torch.Tensor:
        return v.masked_fill_(~mdp.state_mask, 0.0) if fused else v

    if stride is None:
        # Without a graph to keep, write each step into one preallocated (T + 1, B, *state) tensor
        # (a list + stack would hold two copies at the peak).
        centred: list[torch.Tensor] = [v]
        centred_t = None if graph else v.new_empty((horizon + 1, *v.shape))
        if centred_t is not None:
            centred_t[horizon] = v

        def keep(t, vt):
            record(t, vt)
            if centred_t is None:
                centred.append(vt)
            else:
                centred_t[t] = vt

        record(horizon, v)
        backward(v, horizon, 0, keep, main=True)
        if centred_t is None:
            centred_t = torch.stack(centred[::-1], 0)
        if fused:
            centred_t = masked(centred_t) if not graph else centred_t.masked_fill(~mdp.state_mask, 0.0)
        out = LogPlan(
            mdp,
            reward,
            horizon,
            gamma,
            horizon,
            centred=centred_t,
            offset=offset,
            compile=compile,
            reach_goal=reach_goal,
        )
    else:
        ckpt: dict[int, torch.Tensor] = {horizon: v}
        marks = set(checkpoint_times(horizon, stride))

        def keep(t, vt):
            record(t, vt)
            if t in marks:
                ckpt[t] = vt

        record(horizon, v)
        backward(v, horizon, 0, keep, main=True)

        def load(t0: int, t1: int) -> dict[int, torch.Tensor]:
            seg = {t1: ckpt[t1]}
            backward(ckpt[t1], t1, t0, lambda t, vt: seg.__setitem__(t, vt), main=False)
            return {t: masked(vt.clone()) if fused else vt for t, vt in seg.items()}

        out = LogPlan(
            mdp, reward, horizon, gamma, horizon, offset=offset, compile=compile, reach_goal=reach_goal
        )
        out._segments = SegmentCache(horizon, stride, load)
    if probes is not None:
        out.probes, out.probed = probes, probed + offset[probes.time, probes.batch]
    return out
