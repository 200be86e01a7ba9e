"""The consumer side of an export: load ``reward.onnx`` with onnxruntime (no training code) and
check the features it is given against the model card.

    from deep_irl import load_reward_model
    model = load_reward_model("export/")            # a folder with reward.onnx, or the .onnx file
    names = model.feature_names                      # the channel order the model was trained with
    reward = model.predict(features, feature_names=names)   # (C, H, W) or (B, C, H, W) -> (H, W) / (B, H, W)
    cost = model.cost(features, passable, feature_names=names)   # the card's reward-to-cost mapping

A plain array carries no channel names, and channels in another order give wrong costs without a
word: when the card names its channels, ``feature_names=`` is required (or ``strict=False`` to
vouch for the order yourself). The output is checked too: NaN/inf rewards (a broken export) raise
:class:`ModelOutputError` instead of reaching a planner; so do empty batches and maps without a
passable cell.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

CARD_KEY = "deep_irl.model_card"


class FeatureMismatchError(ValueError):
    """Features do not match the model card (channel count, names)."""


class ModelOutputError(ValueError):
    """The model returned NaN/inf for finite features (its weights are broken)."""


class ModelFileError(ValueError):
    """The export cannot be read: not an ONNX file, or no readable deep-irl model card."""


class RewardModel:
    """An exported reward network behind onnxruntime, with its model card."""

    def __init__(self, onnx_path: str | Path, providers: Sequence[str] | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(onnx_path)
        self.primitives_path: Path | None = None  # a lattice export's primitive file (checked)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such ONNX model")
        try:
            self.session = ort.InferenceSession(
                str(self.path), providers=list(providers or ["CPUExecutionProvider"])
            )
        except Exception as e:  # onnxruntime's own error types (InvalidProtobuf, ...)
            raise ModelFileError(
                f"{self.path}: not a readable ONNX model ({type(e).__name__}: {str(e)[:300]}); the file is "
                "damaged or not an export. Re-export it with deep-irl-export."
            ) from e
        meta = self.session.get_modelmeta().custom_metadata_map
        if CARD_KEY not in meta:
            raise ModelFileError(f"{self.path}: no deep-irl model card in the ONNX metadata ({CARD_KEY})")
        try:
            self.card: dict = json.loads(meta[CARD_KEY])
            self.card["input"]["feature_names"], self.card["reward_to_cost"]  # noqa: B018
        except (ValueError, KeyError, TypeError) as e:
            raise ModelFileError(
                f"{self.path}: the model card in the ONNX metadata is damaged ({type(e).__name__}: {e}). "
                "Re-export it with deep-irl-export."
            ) from e
        graph_input = self.session.get_inputs()[0]
        self.input_name = graph_input.name
        # A card edited by hand (or a reward.onnx with another model's card) would fail inside
        # onnxruntime at the first call, naming neither the file nor the card.
        graph_c = graph_input.shape[1] if len(graph_input.shape) > 1 else None
        card_c, names = self.card["input"].get("channels"), self.card["input"]["feature_names"]
        if (isinstance(graph_c, int) and card_c != graph_c) or (names and len(names) != card_c):
            raise ModelFileError(
                f"{self.path}: the model card and the model disagree: damaged export (the card says "
                f"{card_c} channels {list(names)}, the ONNX graph takes {graph_c}). Re-export it with "
                "deep-irl-export."
            )
        self._check_primitives()

    def _check_primitives(self) -> None:
        """A lattice export's primitive file must be the one the card names (its SHA-256): a
        planner that swept the learned cost along other primitives would plan on a reward nobody
        trained."""
        lattice = self.card.get("lattice")
        if lattice is None:
            return
        path = self.path.parent / str(lattice.get("primitives_file", "primitives.json"))
        if not path.is_file():
            raise ModelFileError(
                f"{path}: the lattice export's primitive file is missing (the model card names it). Copy the "
                "whole export folder, or re-export the run with deep-irl-export."
            )
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if digest != lattice.get("primitives_sha256"):
            raise ModelFileError(
                f"{path}: SHA-256 {digest[:12]}... differs from the model card's "
                f"{str(lattice.get('primitives_sha256'))[:12]}...: these are not the primitives the reward was "
                "trained with (the file was edited or replaced). Re-export the run with deep-irl-export."
            )
        self.primitives_path = path

    @property
    def feature_names(self) -> list[str]:
        return list(self.card["input"]["feature_names"])

    @property
    def n_channels(self) -> int:
        return int(self.card["input"]["channels"])

    @property
    def grid(self) -> bool:
        return self.card["map"]["kind"] == "grid"

    def check(
        self, features: np.ndarray, feature_names: Sequence[str] | None = None, strict: bool = True
    ) -> np.ndarray:
        """Validate features against the card; returns them batched, float32, C-contiguous.

        ``strict`` (default): when the card names its channels, ``feature_names`` must be given
        (a plain array says nothing about its channel order); ``strict=False`` trusts the order."""
        x = np.asarray(features)
        spatial = 2 if self.grid else 1
        if x.ndim == spatial + 1:
            x = x[None]
        if x.ndim != spatial + 2:
            layout = self.card["input"]["layout"]
            raise FeatureMismatchError(
                f"{self.path}: features must be {layout} (or unbatched), got shape {x.shape}"
            )
        if x.size == 0:
            raise FeatureMismatchError(
                f"{self.path}: empty features {x.shape} (no map, or a map without cells); give at least one "
                "map of at least one cell"
            )
        if x.shape[1] != self.n_channels:
            raise FeatureMismatchError(
                f"{self.path}: features have {x.shape[1]} channels, the model card expects {self.n_channels}: "
                f"{self.feature_names}"
            )
        if feature_names is None and strict and self.feature_names:
            raise FeatureMismatchError(
                f"{self.path}: pass feature_names= with the features' channel names (the model expects "
                f"{self.feature_names}, in that order), or strict=False if the array is in that order: "
                "a plain array does not say its channel order"
            )
        if feature_names is not None and list(feature_names) != self.feature_names:
            raise FeatureMismatchError(
                f"{self.path}: feature names {list(feature_names)} differ from the model card's {self.feature_names} "
                "(same names, same order)"
            )
        if not np.issubdtype(x.dtype, np.number) or not np.all(np.isfinite(x)):
            raise FeatureMismatchError(f"{self.path}: features must be finite numbers")
        return np.ascontiguousarray(x, dtype=np.float32)

    def predict(
        self, features: np.ndarray, feature_names: Sequence[str] | None = None, strict: bool = True
    ) -> np.ndarray:
        """Rewards for features (B, C, *cells) or (C, *cells); the output drops the batch dim if the
        input had none. Raises :class:`ModelOutputError` on a NaN/inf reward."""
        single = np.asarray(features).ndim == (3 if self.grid else 2)
        x = self.check(features, feature_names, strict)
        out = self.session.run(None, {self.input_name: x})[0]
        if not np.all(np.isfinite(out)):
            raise ModelOutputError(
                f"{self.path}: the model returned {int((~np.isfinite(out)).sum())} NaN/inf rewards for finite "
                "features: its weights are broken (exported from a diverged run?). Re-export from a finite "
                "checkpoint (best.safetensors)."
            )
        return out[0] if single else out

    def cost(
        self,
        features: np.ndarray,
        passable: np.ndarray | None = None,
        feature_names: Sequence[str] | None = None,
        strict: bool = True,
    ) -> np.ndarray:
        """The cost map(s) of the card's ``reward_to_cost`` mapping (impassable cells: inf)."""
        r = self.predict(features, feature_names, strict).astype(np.float64)
        mask = np.ones(r.shape, dtype=bool) if passable is None else np.asarray(passable, dtype=bool)
        if mask.shape != r.shape and mask.shape != r.shape[1:]:
            raise FeatureMismatchError(f"{self.path}: passable {mask.shape} does not match the map {r.shape}")
        axes = tuple(range(-2 if self.grid else -1, 0))
        empty = ~np.broadcast_to(mask, r.shape).any(axis=axes)
        if np.any(empty):
            raise FeatureMismatchError(
                f"{self.path}: a map has no passable cell (all obstacles): its cost map would be all inf. "
                "Check the passable mask (True = free)."
            )
        rc = self.card["reward_to_cost"]
        if rc["offset"] == 0.0 or rc["offset"] == 0:
            cost = rc["floor"] + rc["scale"] * (-r)
        else:  # offset = max over each map's passable cells
            best = np.max(np.where(mask, r, -np.inf), axis=axes, keepdims=True)
            cost = rc["floor"] + rc["scale"] * (best - r)
        return np.where(mask, np.maximum(cost, 0.0), np.inf)


def load_reward_model(path: str | Path, providers: Sequence[str] | None = None) -> RewardModel:
    """Load an exported reward model: an export folder (holding reward.onnx) or the .onnx file."""
    p = Path(path)
    if p.is_dir():
        p = p / "reward.onnx"
    return RewardModel(p, providers)
