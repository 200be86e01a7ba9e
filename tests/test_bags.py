"""Robot poses from bags the tests write with rosbags' own writers (ROS 1 and ROS 2), put in the
map frame and snapped back to the lattice path they were drawn from; bad recordings fail by name."""

import math

import numpy as np
import pytest
import torch

from deep_irl.io.bags import BagError, read_bag_poses, snap_to_lattice
from deep_irl.io.ros_map import cell_to_world
from deep_irl.mdp import StateLatticeMDP, generate_primitives
from deep_irl.planning.search import least_cost_pose_path
from deep_irl.testing.recordings import write_bag

PRIMS = generate_primitives(8, 1.0, 0.5, turns=(1,), reverse=True)
H, W = 16, 18
ORIGIN = (2.0, -1.0)
TRANSFORM = (1.0, -0.5, 0.3)  # the odom frame in the map frame


def _map():
    p = np.ones((H, W), dtype=bool)
    p[5:11, 7:10] = False
    return p


def _truth():
    """A lattice path round the block and its poses in world metres (x, y, yaw)."""
    passable = _map()
    mdp = StateLatticeMDP(torch.from_numpy(passable), PRIMS)
    start = (0 * H + 12) * W + 2
    goal = np.zeros((8, H, W), dtype=bool)
    goal[0, 3, 14] = True
    states, acts, _ = least_cost_pose_path(mdp, 0, np.ones((len(PRIMS), H, W)), start, goal)
    steps = np.stack([states // (H * W), (states // W) % H, states % W, np.r_[acts, -1]], 1)
    pts = []
    for k, r, c, a in steps[:-1].tolist():
        cx, cy = cell_to_world(r, c, 0.5, ORIGIN, (H, W))
        pts += [
            (float(cx) + x, float(cy) + y, yaw) for x, y, yaw in PRIMS.primitives[PRIMS.table[k, a]].poses
        ]
    cx, cy = cell_to_world(steps[0, 1], steps[0, 2], 0.5, ORIGIN, (H, W))
    pts.insert(0, (float(cx), float(cy), float(PRIMS.heading_angles[steps[0, 0]])))
    return steps, np.array(pts)


def _to_odom(pts):
    tx, ty, th = TRANSFORM
    c, s = math.cos(-th), math.sin(-th)
    x, y = pts[:, 0] - tx, pts[:, 1] - ty
    return np.stack([c * x - s * y, s * x + c * y, pts[:, 2] - th], 1)


def _write(path, pts, ros1, msgtype="nav_msgs/msg/Odometry", topic="/odom"):
    write_bag(path, pts, ros1, msgtype, topic)


@pytest.mark.parametrize(
    "ros1,msgtype", [(False, "nav_msgs/msg/Odometry"), (True, "geometry_msgs/msg/PoseStamped")]
)
def test_bag_poses_snap_back_to_their_lattice_path(tmp_path, ros1, msgtype):
    steps, pts = _truth()
    rng = np.random.default_rng(0)
    noisy = pts + np.c_[rng.normal(0, 0.03, (len(pts), 2)), rng.normal(0, 0.02, len(pts))]
    bag = tmp_path / ("drive.bag" if ros1 else "drive")
    _write(bag, _to_odom(noisy), ros1, msgtype)
    poses = read_bag_poses(bag, transform=TRANSFORM)
    assert len(poses) == len(pts) and poses.topic == "/odom"
    assert np.allclose(np.c_[poses.x, poses.y], noisy[:, :2], atol=1e-9)
    snapped = snap_to_lattice(poses, _map(), PRIMS, ORIGIN, tolerance_m=0.2)
    assert np.array_equal(snapped.steps, steps)
    assert snapped.error_m < 0.08


def test_recordings_a_car_cannot_drive_are_rejected_by_name(tmp_path):
    # a sideways shift of 1.5 m with the heading unchanged: no car drives that
    x = np.linspace(3.0, 9.0, 40)
    y = np.where(x < 6.0, 1.0, 2.5)
    pts = np.stack([x, y, np.zeros_like(x)], 1)
    bag = tmp_path / "sideways"
    _write(bag, _to_odom(pts), False)
    poses = read_bag_poses(bag, "/odom", transform=TRANSFORM)
    with pytest.raises(
        BagError, match=r"sideways topic /odom: the closest primitive sequence is .* m from the recording"
    ):
        snap_to_lattice(poses, np.ones((H, W), dtype=bool), PRIMS, ORIGIN, tolerance_m=0.15)
    with pytest.raises(BagError, match="no topic '/gps'"):
        read_bag_poses(bag, "/gps")
    with pytest.raises(BagError, match="no such bag"):
        read_bag_poses(tmp_path / "missing")
    off = tmp_path / "off"
    _write(off, _to_odom(pts + np.array([40.0, 0.0, 0.0])), False)
    with pytest.raises(BagError, match="is off the 16 x 18 map"):
        snap_to_lattice(read_bag_poses(off, transform=TRANSFORM), np.ones((H, W), dtype=bool), PRIMS, ORIGIN)
