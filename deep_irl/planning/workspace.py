"""Reused scratch memory for the partition form's large per-plan buffers (CPU).

A plan of N = 128, B = 16, T = 256 writes 257 slices of 1 MiB and a few 10 MiB weight tensors;
each fresh allocation of that size is a new ``mmap`` whose pages fault in on first write, and on
this project's VM those faults made a plan 1.3-1.4x slower than the same plan in memory already
touched (measured, docs/planner.md). Training plans the same shapes step after step, so the
buffers of a plan that is gone are handed to the next one instead, as torch's CUDA caching
allocator does on a GPU (on CUDA this module allocates plainly and leaves pooling to torch).

A buffer is free when nothing but the pool holds its storage: every tensor handed out is a view
of a pooled base, and a view of that view (a slice a caller kept) holds the storage too, so
memory reached from anywhere is never handed out twice. Contents of a reused buffer are
whatever was there (the semantics of ``torch.empty``). The pool holds at most :func:`set_limit`
bytes (default: a quarter of the machine's memory, 2 GiB where it cannot be read; 6 GiB on a
24 GiB machine) once its buffers are free, the least recently used dropped first (a plan larger
than that still gets its buffers, and the pool keeps the most recent); :func:`clear` drops them
all. What it holds is free memory of past plans kept for the next ones, up to the limit above
what a process uses otherwise (where plans change shape, ``set_limit`` lower trades speed for it).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict

import torch

_LOCK = threading.Lock()


def _default_limit() -> int:
    """A quarter of the machine's physical memory (2 GiB where it cannot be read)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 4
    except (AttributeError, ValueError, OSError):
        return 2 << 30


_LIMIT = _default_limit()
_ENABLED = hasattr(torch._C, "_storage_Use_Count")
# (dtype, numel) -> {id: (base, use count of the base held by the pool alone)}, each bucket in
# order of last use (least recent first: where a free buffer is found first)
_POOL: dict[tuple[torch.dtype, int], OrderedDict[int, tuple[torch.Tensor, int]]] = {}
_BYTES = [0]  # every pooled buffer's bytes, in use or free
_LOOK = 64  # buffers looked at per bucket and request (those in use then go to the back)


def _use_count(base: torch.Tensor) -> int:
    return torch._C._storage_Use_Count(base.untyped_storage()._cdata)


def _take(bucket: OrderedDict) -> torch.Tensor | None:
    """A free buffer of ``bucket`` (marked as just used), or None. Only the least recently used
    ``_LOOK`` are looked at: free buffers gather there, and a bucket whose front is in use (a
    plan alive beside the one asking) is a miss, not a scan of hundreds. The buffers looked at
    and in use go to the back: a long-lived buffer (a checkpoint kept for a whole plan while
    segments are recomputed beside it) must not stand in front of the free ones, or every
    request misses and the pool grows to its limit (measured on the warehouse map, T = 1024:
    6.0 GiB peak and 84 s with four looked at and none moved; 1.7 GiB and 45 s now)."""
    busy = []
    found = None
    for i, (key, (base, alone)) in enumerate(bucket.items()):
        if i == _LOOK:
            break
        if _use_count(base) == alone:
            found = key
            break
        busy.append(key)
    for key in busy:
        bucket.move_to_end(key)
    if found is None:
        return None
    bucket.move_to_end(found)
    return bucket[found][0]


def empty(shape: tuple[int, ...], dtype: torch.dtype, device, offset: int = 0) -> torch.Tensor:
    """An uninitialised tensor of ``shape`` whose storage starts ``offset`` elements in, from a
    free pooled buffer of this dtype when one of the size is there (else one at most twice the
    size: a small plan does not hold a large one's buffer), else newly allocated (CPU only)."""
    m = 1
    for s in shape:
        m *= s
    n = m + offset
    device = torch.device(device)
    if not _ENABLED or device.type != "cpu" or torch.is_inference_mode_enabled():
        return torch.empty(n, dtype=dtype, device=device)[offset:].view(shape)
    with _LOCK:
        bucket = _POOL.get((dtype, n))
        base = _take(bucket) if bucket else None
        if base is None:
            for (dt, size), other in sorted(_POOL.items(), key=lambda kv: kv[0][1]):
                if dt == dtype and n < size <= 2 * n:
                    base = _take(other)
                    if base is not None:
                        break
        if base is None:
            size = n * dtype.itemsize
            if _BYTES[0] + size > _LIMIT:
                _evict(size)
            base = torch.empty(n, dtype=dtype, device=device)
            if _BYTES[0] + size <= _LIMIT:  # else a plain buffer, freed with its last user
                _POOL.setdefault((dtype, n), OrderedDict())[id(base)] = (base, _use_count(base))
                _BYTES[0] += size
        return _on(base, offset, shape)


def _on(base: torch.Tensor, offset: int, shape: tuple[int, ...]) -> torch.Tensor:
    """A contiguous tensor of ``shape`` on ``base``'s storage from ``offset``: not a view (no
    ``_base``), so that torch.compile sees the same kind of input as from ``torch.empty`` and
    does not specialise on the pooled buffer's size."""
    stride, acc = [], 1
    for s in reversed(shape):
        stride.append(acc)
        acc *= s
    t = torch.empty(0, dtype=base.dtype, device=base.device)
    return t.set_(base.untyped_storage(), offset, tuple(shape), tuple(reversed(stride)))


def zeros(shape: tuple[int, ...], dtype: torch.dtype, device, offset: int = 0) -> torch.Tensor:
    """:func:`empty`, zeroed."""
    return empty(shape, dtype, device, offset).zero_()


def _evict(incoming: int) -> None:
    """Drop free buffers, least recently used first, until all pooled buffers and ``incoming``
    bytes fit the limit or none is free (a buffer in use leaves with its last user)."""
    for key in list(_POOL):
        bucket = _POOL[key]
        for k, (base, alone) in list(bucket.items()):
            if _BYTES[0] + incoming <= _LIMIT:
                return
            if _use_count(base) == alone:
                del bucket[k]
                _BYTES[0] -= base.numel() * base.dtype.itemsize
        if not bucket:
            del _POOL[key]


def set_limit(nbytes: int) -> None:
    """The most bytes of pooled buffers kept for reuse (0: keep none once they are free)."""
    global _LIMIT
    with _LOCK:
        _LIMIT = int(nbytes)
        _evict(0)


def limit() -> int:
    """The most bytes of pooled buffers kept for reuse (:func:`set_limit`)."""
    return _LIMIT


def clear() -> None:
    """Drop every pooled buffer (those still in use stay alive with their users)."""
    with _LOCK:
        _POOL.clear()
        _BYTES[0] = 0


def pooled_bytes() -> tuple[int, int]:
    """(bytes in use, bytes free) of the pooled buffers."""
    with _LOCK:
        used = free = 0
        for bucket in _POOL.values():
            for base, alone in bucket.values():
                b = base.numel() * base.dtype.itemsize
                if _use_count(base) == alone:
                    free += b
                else:
                    used += b
        return used, free
