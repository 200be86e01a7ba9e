"""Per-MDP caches of planner constants (the stencils of a grid), held beside the MDP.

A :class:`weakref.WeakKeyDictionary` keyed by the MDP object: the constants live exactly as long
as the MDP, and the MDP's own attributes stay what its class declares (no hidden ``_cache``).
"""

from __future__ import annotations

import weakref
from typing import Any

_CACHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def mdp_cache(mdp: object) -> dict[Any, Any]:
    """The cache dict of ``mdp`` (created empty on first use, dropped with the MDP)."""
    cache = _CACHES.get(mdp)
    if cache is None:
        cache = {}
        _CACHES[mdp] = cache
    return cache
