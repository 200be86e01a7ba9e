"""The one horizon/gamma rule and the one discounted fixed-point loop, shared by soft and hard
value iteration.

    V_{k+1} = T(V_k)  until  ||V_{k+1} - V_k||_inf <= max(tol, 4 eps(dtype) max|V|)

The floor keeps a float32 plan from spinning to ``max_iter`` on a ``tol`` below its resolution
(the change of a float32 V of size 30 cannot fall under ~1e-5; at tol 1e-8 it once ran 100000
iterations under autograd and was killed at 24 GB).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch


class ConvergenceWarning(RuntimeWarning):
    """Discounted value iteration stopped at ``max_iter`` before reaching ``tol``."""


def check_horizon_gamma(horizon: int | None, gamma: float | None) -> tuple[int | None, float]:
    """Validate (horizon, gamma): finite horizon T >= 1 with gamma in (0, 1] (default 1), or
    discounted (horizon None) with gamma in [0, 1). Returns them as (int | None, float)."""
    if horizon is not None:
        horizon = int(horizon)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        gamma = 1.0 if gamma is None else float(gamma)
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1] with a finite horizon, got {gamma}")
        return horizon, gamma
    if gamma is None or not 0.0 <= float(gamma) < 1.0:
        raise ValueError(f"discounted planning (horizon=None) needs gamma in [0, 1), got {gamma}")
    return None, float(gamma)


def fixed_point(
    step: Callable[[torch.Tensor], torch.Tensor],
    v: torch.Tensor,
    *,
    tol: float,
    max_iter: int,
    what: str,
    gamma: float,
) -> tuple[torch.Tensor, int, float, bool]:
    """Iterate ``v = step(v)`` from ``v``; returns (v, iterations, residual, converged).

    Warns :class:`ConvergenceWarning` (naming ``what``) when ``max_iter`` runs out first.
    """
    eps = torch.finfo(v.dtype).eps
    residual, stop, it = float("inf"), tol, 0
    while it < max_iter:
        new = step(v)
        it += 1
        if new.numel():
            d = new.detach()
            residual = float((d - v.detach()).abs().max())
            finite = d[torch.isfinite(d)]  # an infinite entry must not lift the floor to inf
            stop = max(tol, 4.0 * eps * float(finite.abs().max())) if finite.numel() else tol
        else:
            residual = 0.0
        v = new
        if residual <= stop:
            break
    converged = residual <= stop
    if not converged:
        warnings.warn(
            f"{what} did not converge: residual {residual:.3g} > tol {tol:.3g} "
            f"after {it} iterations (gamma={gamma}); raise max_iter or tol",
            ConvergenceWarning,
            stacklevel=3,
        )
    return v, it, residual, converged
