"""Checkpoints: weights, optimiser state and RNG states in one safetensors file, with the resolved
config and the training position as metadata. Written atomically (temporary file + rename), so an
interrupted write never leaves a broken checkpoint; resuming restores everything a run needs to
continue exactly as if it had not stopped. Never pickles modules.

Weights are checked both ways: :func:`save_checkpoint` refuses non-finite model weights (a
diverged run must not replace the last good checkpoint) and :func:`load_checkpoint` refuses a
file that is unreadable (empty, truncated, not safetensors), not deep-irl's, another model's
(the tensors differ from what the model wants) or holds non-finite weights, each with a
:class:`CheckpointError` that names the file and what it holds against what is wanted.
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


class CheckpointError(ValueError):
    """A checkpoint file cannot be used; the message names the file, what it holds and the fix."""


def nonfinite_tensors(tensors: dict[str, torch.Tensor]) -> list[str]:
    """Names of the floating-point tensors that hold NaN or inf."""
    return [k for k, v in tensors.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]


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
    """Write model (+ optimiser, RNG) state to ``path`` atomically.

    Raises :class:`CheckpointError` (and leaves ``path`` as it was) when a model weight is NaN
    or inf."""
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    bad = nonfinite_tensors(tensors)
    if bad:
        raise CheckpointError(
            f"{path}: not saved: the model's weights {[b[len('model.') :] for b in bad][:5]} hold NaN/inf "
            "(the run diverged); the previous checkpoint is kept. Lower the learning rate or clip the gradient norm."
        )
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

    _check_file(path)
    try:
        with safe_open(os.fspath(path), framework="pt") as f:
            meta = f.metadata() or {}
    except Exception as e:  # SafetensorError: empty, truncated, random bytes
        raise CheckpointError(_unreadable(path, e)) from e
    if "deep_irl" not in meta:
        raise CheckpointError(
            f"{path}: a safetensors file but not a deep-irl checkpoint (no 'deep_irl' metadata; "
            f"it holds {sorted(meta)[:5] or 'no metadata'}). Pass a run directory or its "
            "checkpoints/last.safetensors (an export's weights.safetensors is not a checkpoint)."
        )
    try:
        out = json.loads(meta["deep_irl"])
    except json.JSONDecodeError as e:
        raise CheckpointError(
            f"{path}: the checkpoint's metadata is not JSON ({e}); the file is damaged."
        ) from e
    if not isinstance(out, dict) or out.get("format") != FORMAT:
        got = out.get("format") if isinstance(out, dict) else type(out).__name__
        raise CheckpointError(f"{path}: unknown checkpoint format {got!r}, expected {FORMAT!r}")
    return out


def _check_file(path) -> None:
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such checkpoint")
    if os.path.getsize(path) == 0:
        raise CheckpointError(
            f"{path}: the checkpoint is empty (0 bytes): a copy that never finished? "
            "Use another checkpoint (best.safetensors / last.safetensors) or retrain."
        )


def _unreadable(path, e: Exception) -> str:
    return (
        f"{path}: not a readable safetensors checkpoint ({e}): the file is truncated or damaged "
        f"({os.path.getsize(path)} bytes). Use another checkpoint (best.safetensors / last.safetensors) "
        "or retrain."
    )


def load_checkpoint(
    path: str | os.PathLike,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    rng: np.random.Generator | None = None,
    restore_torch_rng: bool = True,
) -> dict:
    """Load ``path`` into ``model`` (and optimiser and RNGs); returns the metadata.

    Raises :class:`CheckpointError` for an unreadable file, another model's tensors or
    non-finite weights (the model is left untouched then)."""
    meta = read_metadata(path)
    try:
        tensors = load_file(os.fspath(path))
    except Exception as e:
        raise CheckpointError(_unreadable(path, e)) from e
    state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    check_state_matches(path, state, model, meta)
    bad = nonfinite_tensors(state)
    if bad:
        raise CheckpointError(
            f"{path}: the weights {bad[:5]} hold NaN/inf (saved by a run that diverged). "
            "Use another checkpoint (best.safetensors) or retrain with a lower optim.lr."
        )
    model.load_state_dict(state)
    if optimizer is not None and "optimizer" in meta:
        try:
            _unflatten_optimizer(optimizer, tensors, meta["optimizer"])
        except (ValueError, KeyError, RuntimeError) as e:
            raise CheckpointError(
                f"{path}: its optimiser state does not fit this optimiser ({e}); the checkpoint was "
                "written with another optim config. Resume with the run's own config."
            ) from e
    if restore_torch_rng and "rng.torch" in tensors:
        torch.set_rng_state(tensors["rng.torch"])
    if rng is not None and "rng_numpy" in meta:
        rng.bit_generator.state = meta["rng_numpy"]
    return meta


def check_state_matches(path, state: dict[str, torch.Tensor], model: torch.nn.Module, meta: dict) -> None:
    """Raise :class:`CheckpointError` unless ``state`` has exactly the model's tensor names and shapes."""
    want = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in state.items()}
    if want == have:
        return
    diffs = [f"{k}: file {have[k]} vs model {want[k]}" for k in want if k in have and have[k] != want[k]]
    diffs += [f"{k}: missing from the file" for k in want if k not in have]
    diffs += [f"{k}: not in the model" for k in have if k not in want]
    cfg_model = (meta.get("config") or {}).get("model") or {}
    held = ", ".join(f"{k}={v}" for k, v in cfg_model.items() if not isinstance(v, (dict, list))) or "?"
    raise CheckpointError(
        f"{path}: holds another model's weights than the {type(model).__name__} wanted here "
        f"({'; '.join(diffs[:4])}{'; ...' if len(diffs) > 4 else ''}). The checkpoint was trained with "
        f"model: {held}. Use that model config (and data with the same feature channels) or another checkpoint."
    )


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
