"""Robot poses from ROS 1 / ROS 2 bags (the ``rosbags`` library, no ROS install) snapped to lattice
paths: how real recordings become car-like demonstrations (docs/car_lattice.md).

* :func:`read_bag_poses` reads a ``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` topic of a
  ``.bag`` file (ROS 1) or a bag folder (ROS 2) and puts the poses in the map frame with a fixed
  transform (x, y, yaw) of the recording frame in the map frame.
* :func:`snap_to_lattice` finds the primitive sequence closest to the recorded poses: the least-cost
  lattice path from the first recorded pose (its cell, the nearest heading) to the last, where a
  cell costs ``0.05 + d^2`` (d: its distance in cells from the recorded track) and a reversing
  primitive 0.5 extra (forward driving is preferred where the track cannot tell). Its *snapping
  error* is the modified Hausdorff distance in metres between the recorded positions and the poses
  of the snapped primitives; beyond ``tolerance_m`` the path is rejected with a :class:`BagError`.

Map convention (docs/data.md): ``origin`` is the world (x, y) of the map's lower-left corner, cell
(r, c) spans x in [ox + c res, ox + (c + 1) res), y in [oy + (H - 1 - r) res, oy + (H - r) res).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from deep_irl.data.worlds.navigation import segment_distance
from deep_irl.io.ros_map import cell_to_world, world_to_cell
from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import PrimitiveSet, wrap_angle
from deep_irl.planning.search import least_cost_pose_path, primitive_costs

POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")


class BagError(ValueError):
    """A bag or a recorded path is unusable; the message names the bag, the topic and the fix."""


@dataclass
class RecordedPoses:
    """Poses of one topic in the map frame: time (s), x, y (m), yaw (rad), each (N,)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    source: str
    topic: str

    def __len__(self) -> int:
        return len(self.t)


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def read_bag_poses(
    path: str | os.PathLike,
    topic: str | None = None,
    transform: tuple[float, float, float] = (0.0, 0.0, 0.0),
    progress: Callable[[int, int], None] | None = None,
) -> RecordedPoses:
    """The poses of ``topic`` (default: the bag's only Odometry / PoseStamped topic) in the map
    frame: p_map = T(transform) p_recorded, with ``transform`` = (x, y, yaw) of the recording frame
    (e.g. ``odom``) in the map frame. ``progress(done, total)`` is called every 1000 messages of
    the topic (and at the end)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    name = os.fspath(path)
    if not os.path.exists(name):
        raise BagError(f"{name}: no such bag (a ROS 1 .bag file or a ROS 2 bag folder). Check the path.")
    try:
        reader = AnyReader([Path(name)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:  # rosbags raises its own errors for unreadable files
        raise BagError(f"{name}: not a readable ROS 1 / ROS 2 bag ({e}). Re-record or convert it.") from e
    try:
        conns = [c for c in reader.connections if c.msgtype in POSE_TYPES]
        if topic is None:
            topics = sorted({c.topic for c in conns})
            if len(topics) != 1:
                raise BagError(
                    f"{name}: {len(topics)} pose topics ({topics}); expected one of type {POSE_TYPES}. "
                    "Name the topic to read."
                )
            topic = topics[0]
        chosen = [c for c in reader.connections if c.topic == topic]
        if not chosen:
            raise BagError(
                f"{name}: no topic {topic!r}; it holds {sorted({c.topic for c in reader.connections})}. Pick one."
            )
        if chosen[0].msgtype not in POSE_TYPES:
            raise BagError(
                f"{name}: topic {topic!r} is {chosen[0].msgtype}, not one of {POSE_TYPES}. Pick a pose topic."
            )
        rows = []
        total = sum(int(c.msgcount) for c in chosen)
        for conn, stamp, raw in reader.messages(connections=chosen):
            msg = reader.deserialize(raw, conn.msgtype)
            pose = msg.pose.pose if conn.msgtype == POSE_TYPES[0] else msg.pose
            rows.append((stamp * 1e-9, pose.position.x, pose.position.y, _yaw(pose.orientation)))
            if progress is not None and len(rows) % 1000 == 0:
                progress(len(rows), total)
        if progress is not None:
            progress(len(rows), total)
    finally:
        reader.close()
    if not rows:
        raise BagError(f"{name}: topic {topic!r} holds no messages. Record the robot's poses on it.")
    t, x, y, yaw = (np.array(v, dtype=np.float64) for v in zip(*sorted(rows), strict=True))
    tx, ty, tth = (float(v) for v in transform)
    c, s = math.cos(tth), math.sin(tth)
    return RecordedPoses(t, tx + c * x - s * y, ty + s * x + c * y, wrap_angle(yaw + tth), name, topic)


@dataclass
class SnappedPath:
    """A recording as a lattice path: steps (L, 4) (heading, row, col, action; last action -1) and
    its snapping error (modified Hausdorff distance, metres)."""

    steps: np.ndarray
    error_m: float


def snap_to_lattice(
    poses: RecordedPoses,
    passable: np.ndarray,
    primitives: PrimitiveSet,
    origin: tuple[float, float] = (0.0, 0.0),
    tolerance_m: float | None = None,
    window: bool = True,
) -> SnappedPath:
    """The primitive sequence closest to ``poses`` on the map ``passable`` (module docstring).

    The search runs first on the part of the map around the recording (its bounding box grown by
    four times the primitives' reach plus the tolerance), so a long drive on a large map stays
    cheap, and on the whole map when that part is too tight (near its edges a pose can be a dead
    end that is not one on the map); the steps are in the whole map's cells."""
    passable = np.asarray(passable, dtype=bool)
    H, W = passable.shape
    res = primitives.grid_resolution
    tol = 2.0 * res if tolerance_m is None else float(tolerance_m)
    where = f"{poses.source} topic {poses.topic}"
    if len(poses) < 2:
        raise BagError(f"{where}: {len(poses)} pose(s); a path needs at least two. Record a longer drive.")
    rows, cols = world_to_cell(poses.x, poses.y, res, origin, (H, W))
    off = (rows < 0) | (rows >= H) | (cols < 0) | (cols >= W)
    if off.any():
        i = int(np.argmax(off))
        raise BagError(
            f"{where}: pose {i} ({poses.x[i]:.3g}, {poses.y[i]:.3g}) m is off the {H} x {W} map. "
            "Give the map the robot drove on, or the right transform into its frame."
        )
    grow = 4 * primitives.margin + int(math.ceil(tol / res)) + 4
    r0, c0 = max(int(rows.min()) - grow, 0), max(int(cols.min()) - grow, 0)
    r1, c1 = min(int(rows.max()) + grow + 1, H), min(int(cols.max()) + grow + 1, W)
    if window and (r0, c0, r1, c1) != (0, 0, H, W):
        part = np.ascontiguousarray(passable[r0:r1, c0:c1])
        # the part's lower-left corner in the world: row r1 - 1, column c0 of the map
        sub_origin = (origin[0] + c0 * res, origin[1] + (H - r1) * res)
        try:
            snapped = snap_to_lattice(poses, part, primitives, sub_origin, tol, window=False)
        except BagError:
            pass  # too tight there (or truly not drivable): the whole map decides, and names its cells
        else:
            snapped.steps[:, 1] += r0
            snapped.steps[:, 2] += c0
            return snapped
    K = primitives.n_headings
    heading = lambda yaw: int(np.argmin(np.abs(wrap_angle(primitives.heading_angles - yaw))))  # noqa: E731
    k0, k1 = heading(poses.yaw[0]), heading(poses.yaw[-1])
    goal = np.zeros((K, H, W), dtype=bool)
    goal[k1, rows[-1], cols[-1]] = True
    mdp = StateLatticeMDP(torch.from_numpy(passable), primitives, goals=torch.from_numpy(goal))
    start = (k0 * H + int(rows[0])) * W + int(cols[0])
    if not bool(mdp.state_mask.reshape(-1)[start]):
        raise BagError(
            f"{where}: the first pose (cell ({rows[0]}, {cols[0]}), heading {k0}) is impassable or a dead end "
            "on this map. Check the map and the transform."
        )
    # distance (cells) of every cell centre from the recorded track (map coordinates in cells)
    track = np.stack([(H - 1 - (poses.y - origin[1]) / res + 0.5), (poses.x - origin[0]) / res - 0.5], 1)
    rr, cc = np.mgrid[0:H, 0:W]
    centres = np.stack([rr.ravel(), cc.ravel()], 1).astype(np.float64)
    seg_a, seg_b = track[:-1], track[1:]
    d = np.sqrt(
        np.min(
            np.stack(
                [
                    segment_distance(centres, seg_a[i : i + 256], seg_b[i : i + 256]).min(1)
                    for i in range(0, len(seg_a), 256)
                ]
            ),
            0,
        )
    )
    cell_cost = 0.05 + (d.reshape(H, W)) ** 2
    edge = primitive_costs(cell_cost, primitives, np.array([0.0, 0.5, 0.0]))
    res_path = least_cost_pose_path(mdp, 0, edge, start, goal)
    if res_path is None:
        raise BagError(
            f"{where}: no primitive sequence of {primitives.source} drives from the first to the last recorded "
            "pose on this map. Use primitives of the robot's turning radius, or check the map."
        )
    states, acts, _ = res_path
    steps = np.stack([states // (H * W), (states // W) % H, states % W, np.r_[acts, -1]], 1)
    # positions of every primitive pose of the snapped path, in metres (world frame)
    pts = [(steps[0, 1], steps[0, 2], 0.0, 0.0)]
    for k, r, c, a in steps[:-1].tolist():
        p = primitives.primitives[int(primitives.table[k, a])]
        pts += [(r, c, px, py) for px, py, _ in p.poses]
    pts = np.array(pts)
    cx, cy = cell_to_world(pts[:, 0], pts[:, 1], res, origin, (H, W))
    a_pts = np.stack([cx + pts[:, 2], cy + pts[:, 3]], 1)
    b_pts = np.stack([poses.x, poses.y], 1)
    dist = np.sqrt(((a_pts[:, None] - b_pts[None]) ** 2).sum(-1))
    error = float(max(dist.min(1).mean(), dist.min(0).mean()))
    if error > tol:
        raise BagError(
            f"{where}: the closest primitive sequence is {error:.3g} m from the recording (tolerance {tol:.3g} m). "
            "The robot drove what these primitives cannot (check the turning radius, the map, the transform) "
            "or raise tolerance_m."
        )
    return SnappedPath(steps.astype(np.int64), error)
