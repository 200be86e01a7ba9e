"""The consumer side of an export: load ``reward.onnx`` with onnxruntime (no training code) and
check the features it is given against the model card.

    from deep_irl import load_reward_model
    model = load_reward_model("export/")            # a folder with reward.onnx, or the .onnx file
    reward = model.predict(features)                 # (C, H, W) or (B, C, H, W) -> (H, W) / (B, H, W)
    cost = model.cost(features)                      # the card's reward-to-cost mapping
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

CARD_KEY = "deep_irl.model_card"


class FeatureMismatchError(ValueError):
    """Features do not match the model card (channel count, names)."""


class RewardModel:
    """An exported reward network behind onnxruntime, with its model card."""

    def __init__(self, onnx_path: str | Path, providers: Sequence[str] | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(onnx_path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such ONNX model")
        self.session = ort.InferenceSession(
            str(self.path), providers=list(providers or ["CPUExecutionProvider"])
        )
        meta = self.session.get_modelmeta().custom_metadata_map
        if CARD_KEY not in meta:
            raise ValueError(f"{self.path}: no deep-irl model card in the ONNX metadata ({CARD_KEY})")
        self.card: dict = json.loads(meta[CARD_KEY])
        self.input_name = self.session.get_inputs()[0].name

    @property
    def feature_names(self) -> list[str]:
        return list(self.card["input"]["feature_names"])

    @property
    def n_channels(self) -> int:
        return int(self.card["input"]["channels"])

    @property
    def grid(self) -> bool:
        return self.card["map"]["kind"] == "grid"

    def check(self, features: np.ndarray, feature_names: Sequence[str] | None = None) -> np.ndarray:
        """Validate features against the card; returns them batched, float32, C-contiguous."""
        x = np.asarray(features)
        spatial = 2 if self.grid else 1
        if x.ndim == spatial + 1:
            x = x[None]
        if x.ndim != spatial + 2:
            layout = self.card["input"]["layout"]
            raise FeatureMismatchError(
                f"{self.path}: features must be {layout} (or unbatched), got shape {x.shape}"
            )
        if x.shape[1] != self.n_channels:
            raise FeatureMismatchError(
                f"{self.path}: features have {x.shape[1]} channels, the model card expects {self.n_channels}: "
                f"{self.feature_names}"
            )
        if feature_names is not None and list(feature_names) != self.feature_names:
            raise FeatureMismatchError(
                f"{self.path}: feature names {list(feature_names)} differ from the model card's {self.feature_names} "
                "(same names, same order)"
            )
        if not np.issubdtype(x.dtype, np.number) or not np.all(np.isfinite(x)):
            raise FeatureMismatchError(f"{self.path}: features must be finite numbers")
        return np.ascontiguousarray(x, dtype=np.float32)

    def predict(self, features: np.ndarray, feature_names: Sequence[str] | None = None) -> np.ndarray:
        """Rewards for features (B, C, *cells) or (C, *cells); the output drops the batch dim if the
        input had none."""
        single = np.asarray(features).ndim == (3 if self.grid else 2)
        x = self.check(features, feature_names)
        out = self.session.run(None, {self.input_name: x})[0]
        return out[0] if single else out

    def cost(
        self,
        features: np.ndarray,
        passable: np.ndarray | None = None,
        feature_names: Sequence[str] | None = None,
    ) -> np.ndarray:
        """The cost map(s) of the card's ``reward_to_cost`` mapping (impassable cells: inf)."""
        r = self.predict(features, feature_names).astype(np.float64)
        mask = np.ones(r.shape, dtype=bool) if passable is None else np.asarray(passable, dtype=bool)
        rc = self.card["reward_to_cost"]
        if rc["offset"] == 0.0 or rc["offset"] == 0:
            cost = rc["floor"] + rc["scale"] * (-r)
        else:  # offset = max over each map's passable cells
            axes = tuple(range(-2 if self.grid else -1, 0))
            best = np.max(np.where(mask, r, -np.inf), axis=axes, keepdims=True)
            cost = rc["floor"] + rc["scale"] * (best - r)
        return np.where(mask, np.maximum(cost, 0.0), np.inf)


def load_reward_model(path: str | Path, providers: Sequence[str] | None = None) -> RewardModel:
    """Load an exported reward model: an export folder (holding reward.onnx) or the .onnx file."""
    p = Path(path)
    if p.is_dir():
        p = p / "reward.onnx"
    return RewardModel(p, providers)
