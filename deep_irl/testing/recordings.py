"""A robot's files, written the way its own tools write them, for tests of the way in: map_server
maps (PGM + YAML, as map_saver writes them), CSV recordings and ROS 1 / ROS 2 bags of poses
(written with rosbags' own writers, no ROS install)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def write_map(
    folder: str | os.PathLike,
    passable: np.ndarray,
    resolution: float,
    origin: Sequence[float] = (0.0, 0.0),
    name: str = "map",
) -> Path:
    """``<folder>/<name>.pgm`` + ``<name>.yaml`` (trinary, free white, occupied black, row 0 at the
    top); returns the YAML's path."""
    from PIL import Image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    img = np.where(np.asarray(passable, dtype=bool), 254, 0).astype(np.uint8)
    Image.fromarray(img, mode="L").save(folder / f"{name}.pgm")
    yaml = folder / f"{name}.yaml"
    yaml.write_text(
        f"image: {name}.pgm\nmode: trinary\nresolution: {resolution}\n"
        f"origin: [{float(origin[0])}, {float(origin[1])}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"
    )
    return yaml


def write_csv(path: str | os.PathLike, poses: np.ndarray, yaw: bool = False, dt: float = 0.1) -> Path:
    """A recording as CSV with a header: ``t,x,y`` (and ``yaw`` with ``yaw``)."""
    poses = np.asarray(poses, dtype=np.float64)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = "t,x,y,yaw" if yaw else "t,x,y"
    rows = [
        ",".join(f"{v:.6f}" for v in ((i * dt, *p[:3]) if yaw else (i * dt, *p[:2])))
        for i, p in enumerate(poses)
    ]
    path.write_text("\n".join([head, *rows]) + "\n")
    return path


def write_bag(
    path: str | os.PathLike,
    poses: np.ndarray,
    ros1: bool = False,
    msgtype: str = "nav_msgs/msg/Odometry",
    topic: str = "/odom",
    dt_ns: int = 10**8,
) -> Path:
    """Poses (L, 3) (x, y, yaw) as a ROS 1 ``.bag`` (``ros1``) or a ROS 2 bag folder, one
    ``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` message each."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Pose, Point, Quat = (
        T["geometry_msgs/msg/Pose"],
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
    )
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(Path(path))
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(Path(path), version=8)
    with writer:
        conn = writer.add_connection(topic, msgtype, typestore=store)
        for i, (x, y, yaw) in enumerate(np.asarray(poses, dtype=np.float64)[:, :3]):
            stamp = 10**9 + i * dt_ns
            extra = {"seq": i} if ros1 else {}
            header = Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="odom", **extra)
            pose = Pose(
                position=Point(x=float(x), y=float(y), z=0.0),
                orientation=Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
            )
            if msgtype == "nav_msgs/msg/Odometry":
                PWC, TWC = (
                    T["geometry_msgs/msg/PoseWithCovariance"],
                    T["geometry_msgs/msg/TwistWithCovariance"],
                )
                Twist, V3 = T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/Vector3"]
                zero = V3(x=0.0, y=0.0, z=0.0)
                msg = T[msgtype](
                    header=header,
                    child_frame_id="base_link",
                    pose=PWC(pose=pose, covariance=np.zeros(36)),
                    twist=TWC(twist=Twist(linear=zero, angular=zero), covariance=np.zeros(36)),
                )
            else:
                msg = T[msgtype](header=header, pose=pose)
            data = store.serialize_ros1(msg, msgtype) if ros1 else store.serialize_cdr(msg, msgtype)
            writer.write(conn, stamp, data)
    return Path(path)


def lattice_drive(
    passable: np.ndarray, primitives, start: tuple[int, int, int], goal: tuple[int, int], origin, cost=None
):
    """(steps (L, 4), poses (M, 3) world x, y, yaw along every primitive) of the least-cost lattice
    path from pose ``start`` (heading, row, col) to cell ``goal``: a drive a car could record."""
    import torch

    from deep_irl.io.ros_map import cell_to_world
    from deep_irl.mdp import StateLatticeMDP
    from deep_irl.planning.search import least_cost_pose_path

    passable = np.asarray(passable, dtype=bool)
    H, W = passable.shape
    K = primitives.n_headings
    res = primitives.grid_resolution
    g = np.zeros((K, H, W), dtype=bool)
    g[:, goal[0], goal[1]] = True
    mdp = StateLatticeMDP(torch.from_numpy(passable), primitives)
    edge = np.ones((len(primitives), H, W)) if cost is None else cost
    k, r, c = start
    found = least_cost_pose_path(mdp, 0, edge, (k * H + r) * W + c, g)
    if found is None:
        raise ValueError(f"no lattice path from {start} to {goal}")
    states, acts, _ = found
    steps = np.stack([states // (H * W), (states // W) % H, states % W, np.r_[acts, -1]], 1)
    cx, cy = cell_to_world(steps[0, 1], steps[0, 2], res, origin, (H, W))
    pts = [(float(cx), float(cy), float(primitives.heading_angles[steps[0, 0]]))]
    for k, r, c, a in steps[:-1].tolist():
        cx, cy = cell_to_world(r, c, res, origin, (H, W))
        pts += [
            (float(cx) + x, float(cy) + y, yaw)
            for x, y, yaw in primitives.primitives[primitives.table[k, a]].poses
        ]
    return steps, np.array(pts)
