"""Export a trained reward network for planners: ONNX + safetensors + config + model card.

``export_model(ckpt, out_dir)`` writes

* ``reward.onnx``: the reward network alone, exported with ``torch.onnx.export(..., dynamo=True)``,
  input ``features`` (B, C, H, W) (grids) or (B, F, S) (lattices) with dynamic batch, height and
  width (node count), output ``reward`` (B, H, W) / (B, S); feature normalisation is inside the
  graph; the model card is also in the ONNX ``metadata_props`` (key ``deep_irl.model_card``);
* ``weights.safetensors`` (the network's state dict, normalisation buffers included);
* ``config.yaml`` (the run's resolved config) and ``model_card.json`` (docs/export.md).

TorchScript is deprecated and pickled modules are not an export.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from safetensors.torch import save_file

import deep_irl
from deep_irl.data import GridDataset, load_dataset
from deep_irl.training.checkpoint import read_metadata
from deep_irl.training.train import PROJECT_ROOT, resolve_path

CARD_KEY = "deep_irl.model_card"
CARD_FORMAT = "deep-irl-model-card/1"


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def reproduce_command(cfg) -> str:
    """The deep-irl-train command line that reproduces a run (its overrides, as Hydra kept them)."""
    try:
        overrides = list(cfg.hydra.overrides.task)
    except Exception:
        overrides = None
    if overrides is None:
        exp = cfg.get("experiment_name", "default")
        overrides = [f"experiment={exp}", f"seed={cfg.seed}"] if exp != "default" else [f"seed={cfg.seed}"]
    return "deep-irl-train " + " ".join(overrides)


def build_card(model, cfg, meta: dict, metrics: dict | None) -> dict:
    """The model card: what a consumer needs to feed the model and read its output."""
    data_path = resolve_path(cfg.data.path)
    ds = load_dataset(data_path)
    grid = isinstance(ds, GridDataset)
    units = list(ds.feature_units) if grid and ds.feature_units is not None else None
    negative = getattr(model, "output", "free") == "negative"
    card = {
        "format": CARD_FORMAT,
        "model": {"class": type(model).__name__, "config": OmegaConf.to_container(cfg.model, resolve=True)},
        "input": {
            "name": "features",
            "layout": "(batch, channel, height, width)" if grid else "(batch, feature, node)",
            "dtype": "float32",
            "channels": len(ds.feature_names),
            "feature_names": list(ds.feature_names),
            "feature_units": units,
            "normalisation": {
                "inside_graph": True,
                "mean": model.feature_mean.tolist(),
                "std": model.feature_std.tolist(),
                "note": "x_normalised = (x - mean) / std per channel, applied by the exported graph",
            },
            "impassable_cells": "give any finite features (0 is fine); their reward is not meaningful",
        },
        "output": {
            "name": "reward",
            "layout": "(batch, height, width)" if grid else "(batch, node)",
            "meaning": "reward collected at every visited cell (node); higher is better",
            "sign": "negative (reward = -softplus(net): a positive cost)" if negative else "any sign",
            "scale": "nats per step of the MaxEnt trajectory model (exp(sum of rewards) ~ path probability)",
        },
        "reward_to_cost": (
            {
                "formula": "cost = -reward",
                "offset": 0.0,
                "scale": 1.0,
                "floor": 0.0,
                "note": "exactly the learned cost; least-cost paths are the model's most likely paths",
            }
            if negative
            else {
                "formula": "cost = max_passable(reward) - reward",
                "offset": "max over passable cells of the map",
                "scale": 1.0,
                "floor": 0.0,
                "note": "shifted so that costs are >= 0; the shift adds a per-step penalty (docs/ros_maps.md)",
            }
        ),
        "map": {
            "kind": "grid" if grid else "lattice",
            "cell_size_m": float(np.median(ds.cell_size)) if grid else None,
            "connectivity": ds.connectivity if grid else None,
            "moves": [list(m) for m in ds.moves] if grid else None,
            "action_names": None if grid else ds.action_names,
        },
        "training": {
            "data": str(cfg.data.path),
            "data_sha256": _sha256(data_path),
            "maps": ds.n_maps,
            "demonstrations": len(ds),
            "split": list(cfg.data.split),
            "algorithm": cfg.trainer.algorithm,
            "objective": cfg.trainer.get("objective", "visitation"),
            "planner": OmegaConf.to_container(cfg.planner, resolve=True),
            "steps": meta.get("step"),
            "metrics": metrics or {},
        },
        "provenance": {
            "deep_irl_version": deep_irl.__version__,
            "git_commit": git_commit(),
            "torch_version": torch.__version__,
            "reproduce": reproduce_command(cfg),
        },
    }
    return card


def export_model(ckpt: str | Path, out_dir: str | Path, opset: int | None = None) -> dict:
    """Export checkpoint ``ckpt`` (a run directory or .safetensors) to ``out_dir``; returns the card."""
    from deep_irl.eval.cli import checkpoint_path, load_trained

    path = checkpoint_path(ckpt)
    meta = read_metadata(path)
    cfg = OmegaConf.create(meta["config"])
    ds = load_dataset(resolve_path(cfg.data.path))
    grid = isinstance(ds, GridDataset)
    n_channels = len(ds.feature_names)
    model, _ = load_trained(path, n_channels)
    model = model.float().eval()
    run_dir = path.parent.parent
    metrics_file = run_dir / "metrics.json"
    metrics = None
    if metrics_file.exists():
        all_metrics = json.loads(metrics_file.read_text())["metrics"]
        metrics = {
            k: v for k, v in all_metrics.items() if k.startswith(("val/", "test/")) and isinstance(v, float)
        }
    card = build_card(model, cfg, meta, metrics)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    example = torch.randn(2, n_channels, 8, 9) if grid else torch.randn(2, n_channels, 11)
    dims = {0: torch.export.Dim("batch", min=1)}
    if grid:
        dims[2] = torch.export.Dim("height", min=2)
        dims[3] = torch.export.Dim("width", min=2)
    else:
        dims[2] = torch.export.Dim("nodes", min=2)
    kwargs = {} if opset is None else {"opset_version": int(opset)}
    program = torch.onnx.export(
        model,
        (example,),
        dynamo=True,
        dynamic_shapes={"features": dims},
        input_names=["features"],
        output_names=["reward"],
        **kwargs,
    )
    program.model.metadata_props[CARD_KEY] = json.dumps(card)
    program.save(str(out / "reward.onnx"))
    save_file(
        {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
        str(out / "weights.safetensors"),
        metadata={CARD_KEY: json.dumps(card)},
    )
    (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    (out / "model_card.json").write_text(json.dumps(card, indent=2))
    return card
