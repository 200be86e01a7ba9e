"""Primitive files with the properties of the files Nav2 ships, for tests that must not depend on
Nav2's own files (a user's clone does not have them).

Nav2's lattice generator writes its poses about one cell apart, and not exactly: 0.0525 m on a
0.05 m grid in its 0.5 m turning-radius samples, so between two poses a curve crosses cells that
neither pose lies in; its first pose is one step from the start (the start pose is not listed),
and its metadata carries keys of its own (``stopping_threshold``,
``trajectory_distinctness_ratio``). :func:`nav2_like_doc` takes deep-irl's own primitives and
resamples every path that way.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from deep_irl.mdp.primitives import generate_primitives


def resample(poses: np.ndarray, spacing: float) -> np.ndarray:
    """Poses (L, 3) of a path from the origin, resampled every ``spacing`` metres along it (by arc
    length of the given poses' polyline, yaw interpolated), the last pose kept exactly."""
    pts = np.vstack([[0.0, 0.0, poses[0, 2]], poses])
    pts[:, 2] = np.unwrap(pts[:, 2])
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts[:, :2], axis=0).T))]
    if s[-1] == 0:
        return poses.copy()
    n = max(1, int(math.floor(s[-1] / spacing)))
    at = np.r_[np.arange(1, n + 1) * spacing, s[-1]]
    at = at[at <= s[-1] + 1e-12]
    if len(at) > 1 and s[-1] - at[-2] < 0.2 * spacing:  # no sliver step before the exact end
        at = np.delete(at, -2)
    out = np.stack([np.interp(at, s, pts[:, i]) for i in range(3)], 1)
    out[-1] = poses[-1]
    out[:, 2] = np.mod(out[:, 2] + math.pi, 2 * math.pi) - math.pi
    return np.round(out, 5)


def nav2_like_doc(
    headings: int = 8,
    turning_radius: float = 0.5,
    resolution: float = 0.05,
    spacing: float = 0.0525,
    reverse: bool = False,
) -> dict:
    """A Nav2-format primitive document (the parsed JSON) whose poses lie ``spacing`` metres apart
    (default: Nav2's 0.0525 m on a 0.05 m grid), with Nav2's extra metadata keys."""
    ps = generate_primitives(headings, turning_radius, resolution, turns=(1,), reverse=reverse)
    doc = ps.to_json()
    meta = doc["lattice_metadata"]
    doc["lattice_metadata"] = {
        "motion_model": meta["motion_model"],
        "turning_radius": meta["turning_radius"],
        "grid_resolution": meta["grid_resolution"],
        "stopping_threshold": 5,
        "num_of_headings": meta["num_of_headings"],
        "trajectory_distinctness_ratio": 0.85,
        "heading_angles": meta["heading_angles"],
        "number_of_trajectories": meta["number_of_trajectories"],
    }
    for p, prim in zip(doc["primitives"], ps.primitives, strict=True):
        p["poses"] = resample(prim.poses, spacing).tolist()
    return doc


def write_nav2_like(path: str | os.PathLike, **kwargs) -> dict:
    """Write :func:`nav2_like_doc` (``kwargs``) to ``path`` as Nav2 writes it; returns the document."""
    doc = nav2_like_doc(**kwargs)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(doc, f, indent=2)
    return doc
