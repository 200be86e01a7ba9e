"""Figures of plans on maps (matplotlib, Agg canvas: no display, no pyplot global state): a grid
plan on a cost map (:func:`plot_plan`) and a car's plan on a pose lattice with its headings
(:func:`plot_lattice_plan`). ``deep-irl-plan`` draws with them."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _background_image(background, cost: np.ndarray, channel: int) -> tuple[np.ndarray, str, str]:
    """(image, colormap, label) for the left panel."""
    occupancy = getattr(background, "occupancy", None)
    if occupancy is not None:  # a RosMap: free white, occupied black, unknown grey
        occ = np.asarray(occupancy).astype(np.float64)
        if occ.shape != cost.shape:
            raise ValueError(f"map {occ.shape} and cost {cost.shape} must have the same (H, W)")
        img = np.where(occ < 0, 0.5, 1.0 - occ / 100.0)
        return img, "gray", "map (occupancy)"
    if background is None:
        return np.isfinite(cost).astype(np.float64), "gray", "passable"
    arr = np.asarray(background)
    if arr.ndim == 3:
        arr = arr[channel]
        label = f"features[{channel}]"
    else:
        label = "map"
    if arr.shape != cost.shape:
        raise ValueError(f"background {arr.shape} and cost {cost.shape} must have the same (H, W)")
    return arr.astype(np.float64), "gray" if arr.dtype == bool else "viridis", label


def plot_plan(
    background,
    cost,
    path: np.ndarray | None,
    expert_path: np.ndarray | None = None,
    out_png: str | os.PathLike = "plan.png",
    *,
    title: str | None = None,
    channel: int = 0,
    dpi: int = 120,
) -> Path:
    """Save a two-panel PNG: the map (left) and the cost map (right), each with the planned path
    (blue, start o, goal x) and, when given, the expert path (green, dashed).

    Args:
        background: a :class:`~deep_irl.io.RosMap`, an (H, W) map (e.g. passable or occupancy),
            features (C, H, W) (channel ``channel`` is shown) or None (the cost map's passable cells).
        cost: (H, W) costs (``inf`` = impassable, drawn black) or a
            :class:`~deep_irl.export.costmap.CostMap`.
        path, expert_path: (L, 2) (row, col) cells, or None.
        out_png: where to write the PNG (folders are created).

    Returns the PNG's path. Row 0 is drawn at the top, as in the map image.
    """
    cost = np.asarray(getattr(cost, "cost", cost), dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost must be (H, W), got {cost.shape}")
    img, cmap, label = _background_image(background, cost, channel)
    fig = Figure(figsize=(11, 5), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    axes[0].imshow(img, cmap=cmap, interpolation="nearest")
    axes[0].set_title(label)
    masked = np.ma.masked_invalid(cost)
    cm = colormaps["YlOrRd"].with_extremes(bad="black")
    im = axes[1].imshow(masked, cmap=cm, interpolation="nearest")
    axes[1].set_title("cost (black: impassable)")
    fig.colorbar(im, ax=axes[1], fraction=0.046, pad=0.04)
    for ax in axes:
        if expert_path is not None and len(expert_path):
            e = np.asarray(expert_path)
            ax.plot(e[:, 1], e[:, 0], "--", color="limegreen", lw=1.8, label="expert")
        if path is not None and len(path):
            p = np.asarray(path)
            ax.plot(p[:, 1], p[:, 0], "-", color="blue", lw=1.8, label="plan")
            ax.plot(p[0, 1], p[0, 0], "o", color="blue", ms=7, mfc="none", mew=2)
            ax.plot(p[-1, 1], p[-1, 0], "x", color="blue", ms=8, mew=2)
        ax.set_xlabel("col")
        ax.set_ylabel("row")
        ax.set_xlim(-0.5, cost.shape[1] - 0.5)
        ax.set_ylim(cost.shape[0] - 0.5, -0.5)
    if (path is not None and len(path)) or (expert_path is not None and len(expert_path)):
        axes[0].legend(loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def plot_lattice_plan(
    cell_cost: np.ndarray,
    passable: np.ndarray,
    primitives,
    steps: np.ndarray | None,
    expert: np.ndarray | None = None,
    out_png: str | os.PathLike = "plan.png",
    *,
    title: str = "",
    dpi: int = 130,
) -> Path:
    """Save a PNG of a lattice plan: the cell cost (black: impassable), the planned path (blue) and
    the expert's (green), drawn through every primitive pose, with the car's heading at every
    lattice pose (magenta where it reverses). ``steps`` / ``expert``: (L, 4) rows (heading, row,
    col, action) of a :class:`~deep_irl.mdp.primitives.PrimitiveSet` ``primitives``."""
    fig = Figure(figsize=(6.4, 5.6), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    img = np.ma.masked_where(~np.asarray(passable, dtype=bool), cell_cost)
    im = ax.imshow(img, cmap=colormaps["YlOrRd"].with_extremes(bad="black"), interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="learned cell cost (black: impassable)")
    for path, colour, label, lw in ((expert, "limegreen", "expert", 5), (steps, "blue", "plan", 2)):
        if path is None:
            continue
        xy = lattice_trace(path, primitives)
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=lw, label=label, alpha=0.8 if lw > 2 else 1.0)
        ang = primitives.heading_angles[path[:, 0]]
        rev = np.r_[primitives.reverse[primitives.table[path[:-1, 0], path[:-1, 3]]], False]
        ax.quiver(
            path[:, 2], path[:, 1], np.cos(ang), -np.sin(ang), color=np.where(rev, "magenta", colour).tolist(),
            angles="xy", scale_units="xy", scale=1.4, width=0.006, zorder=3,
        )  # fmt: skip
    if steps is not None:
        ax.plot(steps[0, 2], steps[0, 1], "o", color="blue", ms=9, mfc="none", mew=2)
        ax.plot(steps[-1, 2], steps[-1, 1], "x", color="blue", ms=10, mew=2)
    ax.set_xlim(-0.5, cell_cost.shape[1] - 0.5)
    ax.set_ylim(cell_cost.shape[0] - 0.5, -0.5)
    ax.set_xlabel("col (x)")
    ax.set_ylabel("row (-y)")
    ax.legend(loc="upper right", fontsize=8, title="arrows: heading (magenta: reversing)", title_fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def lattice_trace(steps: np.ndarray, primitives) -> np.ndarray:
    """(x, y) in cells (col, row) of every primitive pose along a lattice path (for drawing)."""
    res = primitives.grid_resolution
    pts = [(steps[0, 2], steps[0, 1])]
    for k, r, c, a in np.asarray(steps)[:-1].tolist():
        for x, y, _ in primitives.primitives[int(primitives.table[k, a])].poses:
            pts.append((c + x / res, r - y / res))
    return np.array(pts)
