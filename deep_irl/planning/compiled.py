"""When the planner's step kernels run through ``torch.compile``, and the compiled kernels themselves.

The ``compile`` setting (``soft_value_iteration(compile=...)``, ``PlannerSpec.compile``,
``planner.compile``):

* ``False``: eager, every kernel an op-by-op torch function (what the planner always did);
* ``True``: the fused step kernels compiled with inductor (C++ on a CPU, Triton on a GPU);
* ``"auto"`` (the default of ``planner.compile`` and ``PlannerSpec``): compiled where it pays,
  i.e. for problems of at least :data:`AUTO_MIN_CELLS` cells (states over the batch) per step on
  grids, :data:`AUTO_MIN_LATTICE_CELLS` poses on pose lattices, on the fused paths (the partition form:
  :mod:`deep_irl.planning.grid_kernels`, :mod:`deep_irl.planning.lattice_kernels`), eager below
  that and everywhere else (log space, tables).
  A small map's step is a few dozen microseconds of op dispatch either way, and the compiler's
  warm-up (docs/planner.md) would never be paid back there.

Compiled kernels use dynamic shapes (``dynamic=True``): one compilation serves every map size and
batch, so a new map never recompiles. What does compile again is a different dtype, device,
connectivity or kernel variant (each a separate cached kernel with its own code object, so no
kernel comes near dynamo's recompile limit), and a batch of one map (dynamo specialises sizes 0
and 1). Every tensor a step reads at a storage offset that changes (the slices of the stored
recursion) is allocated at an offset of at least 2 (:func:`offset_empty`), since dynamo also
specialises storage offsets 0 and 1.

Under ``"auto"`` a kernel that fails to compile (no C++ compiler, an unsupported platform) warns
once and the planner runs eager from then on; under ``True`` the error is raised.
"""

from __future__ import annotations

import types
import warnings
from collections.abc import Callable

import torch

#: Smallest problem (states over the batch, B K H W on a lattice) that ``compile="auto"``
#: compiles. Measured on this project's 2-core CPU (docs/planner.md, "The stencil floor and the
#: fused step kernels"): at 262,144 cells per step (N = 128, B = 16) the compiled planner is
#: about 2x faster than eager, about 0.5 s saved per call of 512 steps, so its 27-38 s warm-up
#: is repaid after some 70 calls; at a quarter of that size (this threshold: N = 64, B = 16,
#: T = 128) 2.4x, 0.09 s saved per call, after some 400, i.e. within a training run's first few
#: hundred steps. Smaller problems stay eager.
AUTO_MIN_CELLS = 1 << 16
#: The same on a pose lattice (poses over the batch, B K H W). Measured (docs/planner.md): at
#: N = 128, K = 16, B = 8 (2.1M poses) compiling saves about 3 s per call of 512 steps (7.7 s
#: eager, 4.7 s compiled) after a warm-up of 21-42 s; the saving scales with the poses, so at 2^20
#: poses the warm-up is repaid after some 30 calls, and far later below.
AUTO_MIN_LATTICE_CELLS = 1 << 20

COMPILE_MODES = (True, False, "auto")

_KERNELS: dict = {}
_BROKEN: list[str] = []  # why compiling failed under "auto" (then everything runs eager)


def check_mode(compile) -> None:
    """Refuse a ``compile`` setting other than True, False or "auto"."""
    if not any(compile is m or (isinstance(m, str) and compile == m) for m in COMPILE_MODES):
        raise ValueError(f"compile must be True, False or 'auto', got {compile!r}")


def resolve(compile, cells: int, fused: bool = True, min_cells: int = AUTO_MIN_CELLS) -> bool:
    """Whether to run compiled kernels: ``compile`` True / False as given, ``"auto"`` by size
    (``cells`` = states over the batch per step, at least ``min_cells``) on the fused paths only
    (``fused``)."""
    check_mode(compile)
    if compile is True:
        return True
    if compile is False or not fused or _BROKEN:
        return False
    return cells >= min_cells


def _fresh(fn: Callable) -> Callable:
    """A copy of ``fn`` with its own code object: dynamo caches compiled graphs (and counts
    recompilations) per code object, so each kernel variant gets its own cache."""
    code = fn.__code__.replace()
    return types.FunctionType(code, fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)


def compiled(fn: Callable, key: tuple = (), fullgraph: bool = True) -> Callable:
    """``fn`` through ``torch.compile`` (dynamic shapes; one graph unless ``fullgraph=False``,
    which lets dynamo split a kernel it cannot trace whole), cached per (fn, key)."""
    k = (fn, key)
    if k not in _KERNELS:
        _KERNELS[k] = torch.compile(_fresh(fn), dynamic=True, fullgraph=fullgraph)
    return _KERNELS[k]


def kernel(pair: tuple[Callable, Callable], key: tuple, use_compiled: bool, mode) -> Callable:
    """The compiled or the eager member of a (functional, eager) kernel pair. Under ``"auto"``
    the compiled one falls back to the eager one (for good, with one warning) if it cannot be
    compiled."""
    fn, eager = pair
    if not use_compiled:
        return eager
    comp = compiled(fn, key)
    if mode is True:
        return comp

    def run(*args, **kw):
        if _BROKEN:
            return eager(*args, **kw)
        try:
            return comp(*args, **kw)
        except Exception as e:  # noqa: BLE001  (any failure to compile: run eager instead)
            _BROKEN.append(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            warnings.warn(
                f"the planner's fused kernels could not be compiled ({_BROKEN[0]}); running eager "
                "(compile=False skips the attempt)",
                RuntimeWarning,
                stacklevel=2,
            )
            return eager(*args, **kw)

    return run


def offset_empty(shape: tuple[int, ...], dtype: torch.dtype, device, zero: bool = False) -> torch.Tensor:
    """An empty (or zero) tensor whose storage starts 16 elements in: a compiled kernel then sees
    the same storage-offset case (>= 2) for every slice of it (0 and 1 are specialised)."""
    n = 1
    for s in shape:
        n *= s
    fn = torch.zeros if zero else torch.empty
    return fn(n + 16, dtype=dtype, device=device)[16:].view(shape)
