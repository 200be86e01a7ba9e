"""Checkpoints: weights, optimiser state and RNG states in one safetensors file, with the resolved
config and the training position as metadata. Written atomically (temporary file + rename), so an
interrupted write never leaves a broken checkpoint; resuming restores everything a run needs to
continue exactly as if it had not stopped. Never pickles modules.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from deep_irl.files import atomic_write

FORMAT = "deep-irl-checkpoint-1"


def _flatten_optimizer(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    state = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict] = {}
    for pid, st in state["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"optim.{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[k] = v
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _unflatten_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("optim."):
            _, pid, k = key.split(".", 2)
            state.setdefault(int(pid), {})[k] = v
    for pid, sc in meta["scalars"].items():
        state.setdefault(int(pid), {}).update(sc)
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def save_checkpoint(
    path: str | os.PathLike,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    *,
    config: dict | None = None,
    step: int = 0,
    rng: np.random.Generator | None = None,
    extra: dict | None = None,
) -> None:
    """Write model (+ optimiser, RNG) state to ``path`` atomically."""
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    meta: dict[str, Any] = {"format": FORMAT, "step": step, "config": config or {}, "extra": extra or {}}
    if optimizer is not None:
        t, m = _flatten_optimizer(optimizer)
        tensors.update(t)
        meta["optimizer"] = m
    tensors["rng.torch"] = torch.get_rng_state()
    if rng is not None:
        meta["rng_numpy"] = rng.bit_generator.state
    with atomic_write(path) as tmp:
        save_file(tensors, tmp, metadata={"deep_irl": json.dumps(meta, default=_json_default)})


def read_metadata(path: str | os.PathLike) -> dict:
    """The checkpoint's metadata (config, step, ...) without loading tensors into a model."""
    from safetensors import safe_open

    with safe_open(os.fspath(path), framework="pt") as f:
        meta = f.metadata() or {}
    if "deep_irl" not in meta:
        raise ValueError(f"{path}: not a deep-irl checkpoint (no 'deep_irl' metadata)")
    out = json.loads(meta["deep_irl"])
    if out.get("format") != FORMAT:
        raise ValueError(f"{path}: unknown checkpoint format {out.get('format')!r}, expected {FORMAT!r}")
    return out


def load_checkpoint(
    path: str | os.PathLike,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    rng: np.random.Generator | None = None,
    restore_torch_rng: bool = True,
) -> dict:
    """Load ``path`` into ``model`` (and optimiser and RNGs); returns the metadata."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such checkpoint")
    meta = read_metadata(path)
    tensors = load_file(os.fspath(path))
    state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    model.load_state_dict(state)
    if optimizer is not None and "optimizer" in meta:
        _unflatten_optimizer(optimizer, tensors, meta["optimizer"])
    if restore_torch_rng and "rng.torch" in tensors:
        torch.set_rng_state(tensors["rng.torch"])
    if rng is not None and "rng_numpy" in meta:
        rng.bit_generator.state = meta["rng_numpy"]
    return meta


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
