"""TTC-lattice node features about the surrounding traffic, the quantities driver styles differ in.

Why: the TTC features (deep_irl.envs.highway) only see predicted collisions. IDM and MOBIL, the
models behind highway-env's drivers, decide on other quantities: the time gap to the leader
(IDM's desired time headway), the closing speed to it, whether to change lane at all, and the gap
to the vehicle that would follow in the target lane (MOBIL's safety criterion). A reward that can
tell an aggressive from a defensive driver needs those.

Every feature is computed for each lattice node (h, i, j) from the scene at the decision step,
under the lattice's own prediction model: the ego drives at the node's speed v_h from now on, in
lane i, for t = j * dt seconds; every other vehicle keeps its speed and lane. For lane i, the
leader is the nearest vehicle ahead of the ego's projection on that lane and the follower the
nearest one behind (``road.neighbour_vehicles``); gaps are bumper to bumper, within ``RANGE_M``.

| name | value in [0, 1] |
|---|---|
| ``headway`` | time headway to the leader, gap(t) / v_h, clipped to [0, ``HEADWAY_MAX_S``] and divided by it; 1 without a leader; 0 once the predicted gap is <= 0 |
| ``closing_speed`` | max(v_h - v_leader, 0) clipped to ``CLOSING_MAX`` m/s, over it; 0 without a leader |
| ``lane_change`` | 1 in the lanes other than the ego's current one (a node reached by changing lane) |
| ``rear_gap`` | gap(t) to the follower in lane i, clipped to [0, ``REAR_GAP_MAX_M``], over it; 1 without one |
| ``flow_speed`` | 0.5 + (v_h - mean speed of the vehicles in lane i within ``RANGE_M``) / (2 * ``FLOW_SCALE``), clipped to [0, 1]; 0.5 in an empty lane |
"""

from __future__ import annotations

from typing import Any

import numpy as np

TRAFFIC_FEATURE_NAMES: tuple[str, ...] = ("headway", "closing_speed", "lane_change", "rear_gap", "flow_speed")

RANGE_M = 100.0
"""m: vehicles farther than this (ahead or behind) are ignored."""
HEADWAY_MAX_S = 4.0
"""s: headways at or above this read as 1 (free road)."""
CLOSING_MAX = 10.0
"""m/s: closing speeds at or above this read as 1."""
REAR_GAP_MAX_M = 50.0
"""m: follower gaps at or above this read as 1."""
FLOW_SCALE = 10.0
"""m/s: a speed 10 m/s above the lane's flow reads as 1, 10 m/s below as 0."""


def lane_neighbours(
    env: Any, lane_index: tuple
) -> tuple[float | None, float, float | None, float, float | None]:
    """(gap to leader, its speed, gap to follower, its speed, mean speed in range) in one lane."""
    u = env.unwrapped
    ego = u.vehicle
    road = u.road
    lane = road.network.get_lane(lane_index)
    s_ego = lane.local_coordinates(ego.position)[0]
    lead = rear = None
    lead_v = rear_v = 0.0
    speeds = []
    for v in road.vehicles:
        if v is ego:
            continue
        s, lat = lane.local_coordinates(v.position)
        if not lane.on_lane(v.position, s, lat, margin=1):
            continue
        ds = s - s_ego
        if abs(ds) > RANGE_M:
            continue
        speeds.append(float(v.speed * np.cos(v.heading - lane.heading_at(s))))
        half = (v.LENGTH + ego.LENGTH) / 2
        if ds >= 0 and (lead is None or ds - half < lead):
            lead, lead_v = ds - half, speeds[-1]
        elif ds < 0 and (rear is None or -ds - half < rear):
            rear, rear_v = -ds - half, speeds[-1]
    flow = float(np.mean(speeds)) if speeds else None
    return lead, lead_v, rear, rear_v, flow


def traffic_features(env: Any, shape: tuple[int, int, int], speeds: np.ndarray, dt: float) -> np.ndarray:
    """float32 (S, 5) :data:`TRAFFIC_FEATURE_NAMES` of every node of a lattice of ``shape``
    (V, L, T), node index (h * L + i) * T + j as the TTC lattice."""
    V, L, T = shape
    u = env.unwrapped
    ego = u.vehicle
    lanes = u.road.network.all_side_lanes(ego.lane_index)
    road_from, road_to = ego.lane_index[0], ego.lane_index[1]
    v_h = np.asarray(speeds, dtype=np.float64)[:V, None, None]  # (V, 1, 1)
    t = (np.arange(T) * dt)[None, None, :]  # (1, 1, T)
    out = np.zeros((5, V, L, T))
    for i in range(min(L, len(lanes))):
        lead, lead_v, rear, rear_v, flow = lane_neighbours(env, (road_from, road_to, i))
        if lead is None:
            out[0, :, i] = 1.0
        else:
            gap = lead + (lead_v - v_h) * t
            hw = np.where(gap > 0, gap / np.maximum(v_h, 1e-6), 0.0)
            out[0, :, i] = (np.clip(hw, 0.0, HEADWAY_MAX_S) / HEADWAY_MAX_S)[:, 0]
            out[1, :, i] = np.broadcast_to(np.clip(v_h - lead_v, 0.0, CLOSING_MAX) / CLOSING_MAX, (V, 1, T))[
                :, 0
            ]
        if rear is None:
            out[3, :, i] = 1.0
        else:
            gap = rear + (v_h - rear_v) * t
            out[3, :, i] = (np.clip(gap, 0.0, REAR_GAP_MAX_M) / REAR_GAP_MAX_M)[:, 0]
        rel = 0.0 if flow is None else (v_h - flow) / (2 * FLOW_SCALE)
        out[4, :, i] = np.broadcast_to(np.clip(0.5 + rel, 0.0, 1.0), (V, 1, T))[:, 0]
    out[2] = (np.arange(L) != int(ego.lane_index[2]))[None, :, None]
    return out.reshape(5, -1).T.astype(np.float32)


def leader_headway(env: Any) -> float:
    """s: the ego's time headway to the leader in its own lane now (gap / forward speed); nan
    without a leader within ``RANGE_M`` (what the evaluation's headway distribution collects)."""
    ego = env.unwrapped.vehicle
    lead = lane_neighbours(env, ego.lane_index)[0]
    speed = float(ego.speed * np.cos(ego.heading))
    if lead is None or speed <= 0.1:
        return float("nan")
    return max(lead, 0.0) / speed
