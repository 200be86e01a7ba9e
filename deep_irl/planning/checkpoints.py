"""Planner memory sublinear in the horizon: which slices of a finite-horizon recursion a plan keeps.

A finite-horizon plan needs V_t (or Z_t) for every step t in its forward (visitation) pass: T + 1
slices of (B, *state). Within a memory budget the backward pass keeps only every k-th slice
(a *checkpoint*, with what it takes to resume the recursion from there), and the forward pass
recomputes one segment of k steps at a time from the checkpoint at its end: one more backward
pass in all, and memory ~ (T / k) c + k s instead of (T + 1) s, for a checkpoint of c and a step
of s bytes. The best stride is k = sqrt(T c / s), i.e. memory ~ 2 sqrt(T c s).

:func:`checkpoint_stride` picks k from the budget (None: every slice fits, keep them all);
:func:`segments` lists the forward pass's segments in time order; :class:`SegmentCache` holds the
one segment in use. The recursions themselves (log space, partition form) say what a slice and
a checkpoint hold.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

GIB = 2**30
#: The planner's default memory budget for stored recursion slices (GiB): a 24 GiB machine runs a
#: 10^6-cell map at T = 2048 beside its network and data (docs/planner.md).
DEFAULT_MEMORY_GB = 4.0


class MemoryBudgetWarning(RuntimeWarning):
    """Even the best checkpoint stride needs more memory than the planner's budget."""


def checkpoint_stride(
    horizon: int,
    step_bytes: float,
    checkpoint_bytes: float,
    memory_gb: float | None,
    multiple: int = 1,
) -> int | None:
    """The stride k (a multiple of ``multiple``) between kept slices, or None to keep every one.

    ``step_bytes``: what one step keeps; ``checkpoint_bytes``: what one checkpoint keeps (a slice
    and what resuming the recursion from it needs); ``memory_gb``: the budget for both (None:
    unlimited).
    """
    if memory_gb is None or (horizon + 1) * step_bytes <= memory_gb * GIB:
        return None
    k = math.sqrt(horizon * checkpoint_bytes / step_bytes)
    k = max(multiple, multiple * round(k / multiple))
    if k >= horizon:
        return None
    need = (horizon / k) * checkpoint_bytes + (k + 1) * step_bytes
    if need > memory_gb * GIB:
        warnings.warn(
            f"the planner needs about {need / GIB:.2f} GiB for T = {horizon} even with checkpoints every "
            f"{k} steps, more than its memory budget of {memory_gb:g} GiB; it goes ahead (raise the "
            "budget, use fewer maps per batch or windows around the demonstrations)",
            MemoryBudgetWarning,
            stacklevel=3,
        )
    return k


def checkpoint_times(horizon: int, stride: int | None) -> list[int]:
    """The steps whose slices are kept as checkpoints: T, T - k, T - 2k, ... > 0 (all with None)."""
    if stride is None:
        return list(range(horizon, -1, -1))
    return list(range(horizon, 0, -stride))


def segments(horizon: int, stride: int | None) -> list[tuple[int, int]]:
    """The forward pass's segments [t0, t1) in time order; each t1 is a checkpoint."""
    if stride is None:
        return [(0, horizon)]
    tops = checkpoint_times(horizon, stride)
    bottoms = [*tops[1:], 0]
    return [(t0, t1) for t0, t1 in zip(bottoms, tops, strict=True)][::-1]


class SegmentCache:
    """The one recomputed segment in use: ``get(t)`` loads the segment holding step t with
    ``load(t0, t1)`` when it is not the current one (a forward pass walks them in order)."""

    def __init__(self, horizon: int, stride: int | None, load: Callable[[int, int], object]) -> None:
        self.spans = segments(horizon, stride)
        self.load = load
        self.span: tuple[int, int] | None = None
        self.value: object = None

    def span_of(self, t: int) -> tuple[int, int]:
        for t0, t1 in self.spans:
            if t0 <= t < t1:
                return t0, t1
        return self.spans[-1]  # t == T: the last segment's top

    def get(self, t: int) -> object:
        span = self.span_of(t)
        if span != self.span:
            self.value = None  # free the old segment before recomputing the next
            self.value, self.span = self.load(*span), span
        return self.value
