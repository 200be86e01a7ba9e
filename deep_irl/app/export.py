"""``deep-irl-export``: a trained run -> an export folder for planners (Hydra app).

    deep-irl-export ckpt=outputs/train/navigation/<run>        # -> <run>/export/
    deep-irl-export ckpt=<run> out=exports/nav-v1               # -> ./exports/nav-v1/

Writes ``reward.onnx``, ``weights.safetensors``, ``config.yaml`` and ``model_card.json``
(:func:`deep_irl.export.export_model`); the card carries the run's data, the demonstrations it
was trained on, its held-out metrics and the exact command that reproduces it.
"""

from __future__ import annotations

import json
import logging
import subprocess
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from deep_irl.app.commands import run_command
from deep_irl.app.common import (
    CONF_DIR,
    PACKAGE_DIR,
    checkpoint_path,
    display_path,
    load_trained,
    resolve_path,
    run_dir_of_checkpoint,
)
from deep_irl.app.config import ConfigError
from deep_irl.app.overrides import start_command
from deep_irl.data import PoseLatticeDataset, load_dataset
from deep_irl.data.rules import use_primitives
from deep_irl.export.onnx_model import export_model, sha256
from deep_irl.mdp.primitives import FEATURE_NAMES
from deep_irl.training.checkpoint import read_metadata

log = logging.getLogger("deep_irl.export")


def source_commit() -> str | None:
    """The git commit of deep-irl's source tree, when it runs from a checkout (not when installed)."""
    root = PACKAGE_DIR.parent
    if not (root / "pyproject.toml").exists() or not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def run_export(cfg: DictConfig) -> dict:
    """``deep-irl-export``: export ``cfg.ckpt`` to ``cfg.out`` and print what was written."""
    card = export_run(cfg.ckpt, cfg.out, cfg.get("opset"), data_path=cfg.get("data_path"))
    out = Path(card["provenance"]["export_dir"])
    onnx = card["onnx"]
    print(
        f"exported {card['model']['class']} ({card['input']['channels']} channels: {card['input']['feature_names']}; "
        f"ONNX opset {onnx['opset']}, IR {onnx['ir_version']})"
    )
    names = ["reward.onnx", "weights.safetensors", "config.yaml", "model_card.json"]
    if "lattice" in card:
        names.append("primitives.json")
        lat = card["lattice"]
        costs = ", ".join(f"{k} {v:.4g}" for k, v in lat["primitive_costs"].items())
        notes = [
            f"{k} folded into {v['into']} (x{v['ratio']:.4g})"
            for k, v in lat["collinear_features"]["folded"].items()
        ]
        notes += [f"no primitive has {k}" for k in lat["collinear_features"]["absent"]]
        print(f"lattice: primitive costs {costs}" + (f" ({'; '.join(notes)})" if notes else ""))
    for name in names:
        print(f"  {display_path(out / name)}")
    return card


def export_run(
    ckpt: str | Path,
    out: str | Path | None = None,
    opset: int | None = None,
    data_path: str | Path | None = None,
) -> dict:
    """Export a run (its directory or checkpoint) to ``out`` (default ``<run dir>/export``); returns
    the model card. ``data_path``: the run's training dataset where it is now, when it has moved
    since training (default: the ``data.path`` the run recorded)."""
    ckpt = checkpoint_path(ckpt)
    meta = read_metadata(ckpt)
    run_cfg = OmegaConf.create(meta["config"])
    run_dir = run_dir_of_checkpoint(ckpt)
    out = resolve_path(out) if out else run_dir / "export"
    data_path = resolve_path(data_path or run_cfg.data.path)
    if not data_path.is_file():
        raise ConfigError(
            f"{data_path}: the run's training dataset is not there (moved or deleted since training). "
            "The export reads it for the model card (its channel names and units, how features are "
            "extracted from a map, the maps and demonstrations it holds; a lattice's primitives): "
            "give its new place with data_path=<file>"
        )
    ds = load_dataset(data_path)
    if run_cfg.data.get("primitives"):  # the run drove its paths with another primitive file
        ds = use_primitives(ds, resolve_path(run_cfg.data.primitives))
    model, _ = load_trained(ckpt, len(ds.feature_names), feature_names=ds.feature_names, **ds.model_kwargs)
    card_extra = None
    if isinstance(ds, PoseLatticeDataset):
        # A lattice reward exports its cell cost as today (reward.onnx, cost maps); the primitives it
        # is swept along, their learned penalties and the primitive file's hash go into the card.
        card_extra, model, ds = lattice_card(model, ds, resolve_path(out) if out else run_dir / "export")
    extra = meta.get("extra", {})
    metrics = {}
    metrics_file = run_dir / "metrics.json"
    if metrics_file.exists():
        try:
            every = json.loads(metrics_file.read_text())["metrics"]
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ConfigError(
                f"{metrics_file}: not a deep-irl metrics file ({type(e).__name__}: {e}); the card needs the "
                "run's held-out metrics. Re-run deep-irl-eval, or move the damaged file away to export without them."
            ) from e
        metrics = {k: v for k, v in every.items() if k.startswith(("val/", "test/")) and isinstance(v, float)}
    trained_on = extra.get("trained_on", {})
    training = {
        "data": str(run_cfg.data.path),
        **({"data_read_from": str(data_path)} if data_path != resolve_path(run_cfg.data.path) else {}),
        "data_sha256": sha256(data_path),
        "maps": ds.n_maps,
        "demonstrations": len(ds),
        "trained_on_maps": trained_on.get("train_maps"),
        "trained_on_demonstrations": trained_on.get("train_demos"),
        "augment": trained_on.get("augment", "none"),  # recorded ones; x augmented_copies in training
        "augmented_copies": trained_on.get("augmented_copies", 1),
        "split": list(run_cfg.data.split),
        "algorithm": run_cfg.trainer.algorithm,
        "objective": run_cfg.trainer.get("objective", "visitation"),
        "planner": OmegaConf.to_container(run_cfg.planner, resolve=True),
        "steps": meta.get("step"),
        "metrics": metrics,
    }
    prov = extra.get("provenance", {})
    provenance = {
        "git_commit": source_commit(),
        "reproduce": prov.get("reproduce", "unknown (checkpoint written before deep-irl recorded commands)"),
        "overrides": prov.get("overrides"),
        "checkpoint": str(ckpt),
        "export_dir": str(out),
    }
    config = OmegaConf.to_container(run_cfg, resolve=True)
    return export_model(
        model,
        ds,
        out,
        training=training,
        provenance=provenance,
        config=config,
        opset=opset,
        card_extra=card_extra,
    )


def lattice_card(model, ds, out: Path) -> tuple[dict, object, object]:
    """(card entries, the cell-cost network to export, the maps as a grid dataset) of a lattice
    run; writes the primitive file beside the export (``primitives.json``)."""
    out.mkdir(parents=True, exist_ok=True)
    prim_file = out / "primitives.json"
    ds.primitives.save(prim_file)
    prims = ds.primitives
    card = {
        "lattice": {
            "reward": "r(s, p) = -len(p) * mean over p's swept cells of cost - w . phi(p); cost = -reward.onnx output",
            "primitives_file": prim_file.name,
            "primitives_sha256": sha256(prim_file),
            "source_primitives_sha256": prims.sha256,
            "motion_model": prims.motion_model,
            "num_of_headings": prims.n_headings,
            "turning_radius_m": prims.turning_radius,
            "grid_resolution_m": prims.grid_resolution,
            "number_of_primitives": len(prims),
            "primitive_features": list(FEATURE_NAMES),
            "primitive_weights": model.weight_dict(),  # w of w . phi(p), exactly (what a planner uses)
            # the costs these primitives let the data tell apart (8 headings: turn and heading change
            # move together, one cost per turn; a forward-only file: no reverse cost)
            "primitive_costs": prims.penalty_costs(model.weight_dict()),
            "collinear_features": {
                "folded": {
                    k: {"into": v[0], "ratio": v[1]} for k, v in prims.collinear_features()["folded"].items()
                },
                "absent": prims.collinear_features()["absent"],
            },
            "length_unit": "cells (trajectory_length / grid_resolution)",
        }
    }
    return card, model.cell, ds.to_grid(drop_unprojectable=True)


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="export")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_export, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-export``."""
    start_command("deep-irl-export", "export", log)
    _hydra_main()


if __name__ == "__main__":
    main()
