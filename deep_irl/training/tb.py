"""TensorBoard logging: namespaced scalars and colour-mapped map images (docs/metrics.md lists the tags)."""

from __future__ import annotations

import os

import numpy as np
import torch


class Logger:
    """A thin wrapper over ``SummaryWriter`` that does nothing when disabled (e.g. on rank > 0)."""

    def __init__(self, log_dir: str | None, enabled: bool = True) -> None:
        self.enabled = enabled and log_dir is not None
        self.writer = None
        self.log_dir = log_dir
        if self.enabled:
            from torch.utils.tensorboard import SummaryWriter

            os.makedirs(log_dir, exist_ok=True)
            self.writer = SummaryWriter(log_dir)

    def scalars(self, values: dict[str, float], step: int) -> None:
        if self.writer is None:
            return
        for k, v in values.items():
            if v is not None and np.isfinite(v):
                self.writer.add_scalar(k, float(v), step)

    def image(self, tag: str, array: np.ndarray, step: int, mask: np.ndarray | None = None) -> None:
        """A (H, W) map as a viridis image (impassable cells grey)."""
        if self.writer is None:
            return
        self.writer.add_image(tag, colorize(array, mask), step, dataformats="HWC")

    def video(self, tag: str, frames: np.ndarray, step: int, fps: int = 5) -> None:
        """(T, H, W, 3) uint8 frames as a TensorBoard video (needs moviepy<2), else an image strip."""
        if self.writer is None:
            return
        try:
            vid = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).unsqueeze(0)
            self.writer.add_video(tag, vid, step, fps=fps)
        except Exception:  # moviepy missing: fall back to a strip of frames
            picks = frames[:: max(1, len(frames) // 8)][:8]
            self.writer.add_image(
                tag + "_strip", np.concatenate(list(picks), axis=1), step, dataformats="HWC"
            )

    def figure(self, tag: str, fig, step: int) -> None:
        if self.writer is not None:
            self.writer.add_figure(tag, fig, step)

    def hparams(self, hparams: dict, metrics: dict) -> None:
        if self.writer is None:
            return
        clean = {k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in hparams.items()}
        mets = {
            f"hparam/{k}": float(v)
            for k, v in metrics.items()
            if isinstance(v, (int, float)) and np.isfinite(v)
        }
        self.writer.add_hparams(clean, mets, run_name="hparams")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.flush()
            self.writer.close()


def colorize(array: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W) floats -> (H, W, 3) uint8 viridis, scaled to the range over ``mask``."""
    from matplotlib import colormaps

    a = np.asarray(array, dtype=np.float64)
    m = np.ones_like(a, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    vals = a[m]
    lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (0.0, 1.0)
    scaled = (a - lo) / (hi - lo) if hi > lo else np.zeros_like(a)
    rgb = colormaps["viridis"](np.clip(scaled, 0, 1))[..., :3]
    rgb[~m] = 0.5
    return (rgb * 255).astype(np.uint8)
