"""Export a trained reward network for planners: ONNX + safetensors + config + model card.

``export_model(model, dataset, out_dir)`` writes

* ``reward.onnx``: the reward network alone, exported with ``torch.onnx.export(..., dynamo=True)``,
  input ``features`` (B, C, H, W) (grids) or (B, F, S) (lattices) with dynamic batch, height and
  width (node count), output ``reward`` (B, H, W) / (B, S); feature normalisation is inside the
  graph; the model card is also in the ONNX ``metadata_props`` (key ``deep_irl.model_card``). The
  file uses opset 18 by default and declares the lowest ONNX IR version its opsets allow (IR 8
  for opset 18), so that older ONNX Runtimes read it (IR 10 is refused by ONNX Runtime <= 1.17;
  the export reads in ONNX Runtime 1.16.3, tested);
* ``weights.safetensors`` (the network's state dict, normalisation buffers included);
* ``config.yaml`` (the run's resolved config, when given) and ``model_card.json``.

A library function: it takes the model and the dataset it was trained on (for the feature names,
units and extraction settings), plus plain dicts describing training and provenance; no Hydra.
TorchScript is deprecated and pickled modules are not an export.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import os
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np
import torch
import yaml
from safetensors.torch import save_file

from deep_irl.data import GridDataset, TTCLatticeDataset
from deep_irl.files import atomic_write
from deep_irl.rewards import RewardNet

CARD_KEY = "deep_irl.model_card"
CARD_FORMAT = "deep-irl-model-card/1"
# Opset 18 (IR 8): read by ONNX Runtime 1.16.3 (tested) and newer; torch's exporter defaults to 20.
DEFAULT_OPSET = 18
# Dataset meta keys that say how features were extracted from a map (deep_irl.io.ros_map):
# deep-irl-costmap must extract a new map's features the same way.
EXTRACTION_KEYS = (
    "unknown_passable",
    "lethal_threshold",
    "distance_clip",
    "occupancy_channel",
    "extra_layers",
)


class ExportError(ValueError):
    """The model cannot be exported as it is (e.g. NaN/inf weights); the message says which."""


def sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def feature_extraction(dataset: GridDataset | TTCLatticeDataset) -> dict | None:
    """How the dataset's features were made from a map (ROS maps), or None (procedural worlds)."""
    meta = dataset.meta or {}
    if meta.get("source") != "ros_map":
        return None
    out = {"source": "ros_map"}
    out.update({k: meta[k] for k in EXTRACTION_KEYS if k in meta})
    return out


def package_version() -> str:
    try:
        return metadata.version("deep-irl")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown"


def build_card(
    model: RewardNet,
    dataset: GridDataset | TTCLatticeDataset,
    training: dict | None = None,
    provenance: dict | None = None,
    model_config: dict | None = None,
) -> dict:
    """The model card: what a consumer needs to feed the model and read its output."""
    grid = isinstance(dataset, GridDataset)
    units = list(dataset.feature_units) if grid and dataset.feature_units is not None else None
    negative = getattr(model, "output", "free") == "negative"
    return {
        "format": CARD_FORMAT,
        "model": {"class": type(model).__name__, "config": model_config},
        "input": {
            "name": "features",
            "layout": "(batch, channel, height, width)" if grid else "(batch, feature, node)",
            "dtype": "float32",
            "channels": len(dataset.feature_names),
            "feature_names": list(dataset.feature_names),
            "feature_units": units,
            "feature_extraction": feature_extraction(dataset),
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
                "note": "shifted so that costs are >= 0; the shift adds a per-step penalty (docs/nav2.md)",
            }
        ),
        "map": {
            "kind": "grid" if grid else "lattice",
            "cell_size_m": float(np.median(dataset.cell_size)) if grid else None,
            "connectivity": dataset.connectivity if grid else None,
            "moves": [list(m) for m in dataset.moves] if grid else None,
            "action_names": None if grid else dataset.action_names,
        },
        "training": dict(training or {}),
        "provenance": {
            "deep_irl_version": package_version(),
            "torch_version": torch.__version__,
            **(provenance or {}),
        },
    }


def export_model(
    model: RewardNet,
    dataset: GridDataset | TTCLatticeDataset,
    out_dir: str | os.PathLike,
    *,
    training: dict | None = None,
    provenance: dict | None = None,
    config: dict | None = None,
    opset: int | None = None,
    card_extra: dict | None = None,
) -> dict:
    """Export ``model`` (trained on ``dataset``'s features) to ``out_dir``; returns the model card.

    ``training`` and ``provenance`` go into the card as given (e.g. the data file, the number of
    demonstrations trained on, held-out metrics; the command that reproduces the run); ``config``
    (the run's resolved config, a plain dict) is written as ``config.yaml`` and its ``model``
    entry describes the network in the card. ``card_extra``: further top-level card entries (e.g.
    ``lattice``: a lattice reward's primitive weights and primitive file hash).
    """
    bad = [
        k
        for k, v in model.state_dict().items()
        if v.is_floating_point() and not bool(torch.isfinite(v).all())
    ]
    if bad:
        raise ExportError(
            f"{out_dir}: not exported: the model's weights {bad[:5]} hold NaN/inf (a diverged run); a planner "
            "would get NaN costs. Export a finite checkpoint (best.safetensors) instead."
        )
    model = model.float().eval()
    grid = isinstance(dataset, GridDataset)
    n_channels = len(dataset.feature_names)
    from onnx import helper

    opset = DEFAULT_OPSET if opset is None else int(opset)
    card = build_card(model, dataset, training, provenance, (config or {}).get("model"))
    card.update(card_extra or {})
    card["onnx"] = {
        "opset": opset,
        "ir_version": helper.find_min_ir_version_for([helper.make_opsetid("", opset)]),
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    example = torch.randn(2, n_channels, 8, 9) if grid else torch.randn(2, n_channels, 11)
    dims = {0: torch.export.Dim("batch", min=1)}
    if grid:
        dims[2] = torch.export.Dim("height", min=2)
        dims[3] = torch.export.Dim("width", min=2)
    else:
        dims[2] = torch.export.Dim("nodes", min=2)
    kwargs = {"opset_version": opset}
    with _quiet():
        program = torch.onnx.export(
            model,
            (example,),
            dynamo=True,
            verbose=False,
            dynamic_shapes={"features": dims},
            input_names=["features"],
            output_names=["reward"],
            **kwargs,
        )
    program.model.metadata_props[CARD_KEY] = json.dumps(card)
    onnx_path = out / "reward.onnx"
    with _quiet():
        program.save(str(onnx_path))
    lower_ir_version(onnx_path)
    with atomic_write(out / "weights.safetensors") as tmp:  # (safetensors alone writes 0600)
        save_file(
            {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
            tmp,
            metadata={CARD_KEY: json.dumps(card)},
        )
    if config is not None:
        (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    (out / "model_card.json").write_text(json.dumps(card, indent=2))
    return card


def lower_ir_version(path: Path) -> int:
    """Set the file's IR version to the lowest its opset imports allow; returns it."""
    import onnx
    from onnx import helper

    m = onnx.load(str(path))
    lowest = helper.find_min_ir_version_for(list(m.opset_import), ignore_unknown=True)
    if lowest < m.ir_version:
        m.ir_version = lowest
        onnx.checker.check_model(m)
        onnx.save(m, str(path))
    return int(m.ir_version)


@contextlib.contextmanager
def _quiet():
    """torch.onnx's progress lines and warnings are not the user's business: hold them back."""
    sink = io.StringIO()
    before = logging.root.manager.disable
    logging.disable(logging.WARNING)  # the optimiser passes log INFO lines ("Removed 2 unused nodes")
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(sink):
            warnings.simplefilter("ignore")
            yield
    finally:
        logging.disable(before)
