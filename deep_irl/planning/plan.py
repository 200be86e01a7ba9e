"""Plan types: what soft value iteration returns, one subclass per recursion.

A :class:`SoftPlan` holds V_t (finite horizon, t = 0..T, V_T = 0) or V (discounted) and
recomputes everything else from it:

    Q_t(s, a) = r(s, a) + gamma E[V_{t+1}(s') | s, a],   log pi_t(a|s) = Q_t(s, a) - V_t(s)

How V is stored is the subclass's business (:class:`~deep_irl.planning.log_space.LogPlan`: centred
values + float64 per-map offsets; :class:`~deep_irl.planning.partition.PartitionPlan`: rescaled
Z with a :class:`Fallback` for maps replanned in float64 or log space), and so is the forward
pass, :meth:`SoftPlan.visitation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from deep_irl.planning.bellman import MDPLike, is_state_reward, q_values
from deep_irl.planning.starts import Probes, Starts


class SoftPlan:
    """The result of soft value iteration (base class; see the module docstring).

    Attributes:
        mdp: the MDP planned on.
        reward: (B, *state) state reward or (B, A, *state) state-action reward, as given (zeroed
            off the states).
        horizon: T for a finite horizon, None when discounted.
        gamma: the discount.
        iterations: backups performed (T for a finite horizon).
        residual: last sup-norm change of V (discounted; 0 for a finite horizon).
        converged: the stopping rule was met (always True for a finite horizon).
        compile: the per-step kernels run through ``torch.compile`` (the forward pass too).
        method: ``"log"`` or ``"partition"``, which recursion produced the values (a label).
    """

    method: str = "log"

    def __init__(
        self,
        mdp: MDPLike,
        reward: torch.Tensor,
        horizon: int | None,
        gamma: float,
        iterations: int,
        residual: float = 0.0,
        converged: bool = True,
        compile: bool = False,
    ) -> None:
        self.mdp = mdp
        self.reward = reward
        self.horizon = horizon
        self.gamma = gamma
        self.iterations = iterations
        self.residual = residual
        self.converged = converged
        self.compile = compile
        self._values: torch.Tensor | None = None
        # Points whose V_t the backward pass recorded (finite horizon), and their values (float64).
        self.probes: Probes | None = None
        self.probed: torch.Tensor | None = None

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(method={self.method!r}, horizon={self.horizon}, gamma={self.gamma}, "
            f"batch={self.mdp.batch_size}, iterations={self.iterations}, residual={self.residual:.3g}, "
            f"converged={self.converged})"
        )

    # ------------------------------------------------------------------ what subclasses provide
    def _step_values(self, t: int) -> torch.Tensor:
        """V_t (B, *state) for 0 <= t <= T."""
        raise NotImplementedError

    def visitation(
        self,
        starts: Starts,
        per_action: bool = False,
        *,
        tol: float = 1e-10,
        max_iter: int = 100_000,
        compile: bool = False,
    ) -> torch.Tensor:
        """Expected visitations from checked ``starts``: (B, *state) or (B, A, *state)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ derived
    @property
    def values(self) -> torch.Tensor:
        """(T + 1, B, *state) for a finite horizon (``values[T] == 0``), else (B, *state).
        Impassable cells hold 0. Built on first access for finite-horizon plans."""
        if self._values is None:
            self._values = torch.stack([self._step_values(t) for t in range(self.horizon + 1)])
        return self._values

    @property
    def state_action_reward(self) -> bool:
        return not is_state_reward(self.mdp, self.reward)

    def state_values(self, t: int | None = None) -> torch.Tensor:
        """V_t (finite horizon) or V (discounted), (B, *state)."""
        if self.horizon is None:
            return self.values
        if not 0 <= t <= self.horizon:
            raise IndexError(f"time step {t} outside 0..{self.horizon}")
        if self._values is None:
            return self._step_values(t)
        return self._values[t]

    def centred_values(self, t: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(v_t, c_t) with V_t = v_t + c_t: c_t (B,) float64 a per-map offset, v_t small.

        Policies and visitations use v_t (softmax is shift-invariant) to keep float32 precise.
        """
        v = self.state_values(t)
        return v, torch.zeros(v.shape[0], dtype=torch.float64, device=v.device)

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


@dataclass
class Fallback:
    """Maps of a batch that were replanned by another recursion: ``plan`` covers the maps
    ``maps`` (B_f,) of the parent plan, in that order, and answers for their values and
    visitations."""

    maps: torch.Tensor
    plan: SoftPlan

    @property
    def method(self) -> str:
        """``"float64 partition"`` or ``"log space"``: how the maps were replanned."""
        return "float64 partition" if self.plan.method == "partition" else "log space"
