"""A brute-force dense model of a kinematic state lattice, built pose by pose from a primitive file's
JSON document with plain Python loops (docs/car_lattice.md states the rules).

It shares no code with :mod:`deep_irl.mdp.state_lattice` or :mod:`deep_irl.mdp.primitives`: it
reads the JSON itself, rounds poses to cells itself, finds the cells each segment of a primitive's
path touches itself (by distances between the segment and each cell's square, not by clipping) and
checks every swept cell of every primitive at every pose, so agreement with the fast operators is
evidence that they implement the rules.
"""

from __future__ import annotations

import math

import numpy as np

from deep_irl.testing.dense import DenseMDP


def _cell(v: float, res: float) -> int:
    q = round(v / res, 9)
    return int(math.copysign(math.floor(abs(q) + 0.5), q))


def _point_segment(p, a, b) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    n = dx * dx + dy * dy
    t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / n))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def _segments_distance(a, b, c, d) -> float:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return 0.0
    return min(
        _point_segment(c, a, b), _point_segment(d, a, b), _point_segment(a, c, d), _point_segment(b, c, d)
    )


def touched_cells(poses, res: float) -> set[tuple[int, int]]:
    """(dr, dc) of every cell whose closed square the primitive's path (the start cell's centre,
    then its poses) comes within 1e-9 cells of."""
    pts = [(0.0, 0.0)] + [(round(-y / res, 9), round(x / res, 9)) for x, y, _ in poses]
    out = set()
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        for i in range(math.floor(min(a[0], b[0])) - 1, math.ceil(max(a[0], b[0])) + 2):
            for j in range(math.floor(min(a[1], b[1])) - 1, math.ceil(max(a[1], b[1])) + 2):
                lo_r, hi_r, lo_c, hi_c = i - 0.5, i + 0.5, j - 0.5, j + 0.5
                inside = any(lo_r <= p[0] <= hi_r and lo_c <= p[1] <= hi_c for p in (a, b))
                corners = [(lo_r, lo_c), (lo_r, hi_c), (hi_r, hi_c), (hi_r, lo_c)]
                edges = zip(corners, corners[1:] + corners[:1], strict=True)
                if inside or min(_segments_distance(a, b, e, f) for e, f in edges) <= 1e-9:
                    out.add((i, j))
    return out


def dense_state_lattice(
    passable: np.ndarray,
    doc: dict,
    goals: np.ndarray | None = None,
    goal_cells: np.ndarray | None = None,
    stay: bool = False,
) -> DenseMDP:
    """Dense P (S, A, S) of one (H, W) map; S = K * H * W poses, flat index (k * H + r) * W + c."""
    passable = np.asarray(passable, dtype=bool)
    H, W = passable.shape
    meta = doc["lattice_metadata"]
    res = float(meta["grid_resolution"])
    K = int(meta["num_of_headings"])
    per_heading: list[list[dict]] = [[] for _ in range(K)]
    for p in doc["primitives"]:
        per_heading[p["start_angle_index"]].append(p)
    n_prim = max(len(v) for v in per_heading)
    A = n_prim + int(stay)
    S = K * H * W

    def idx(k: int, r: int, c: int) -> int:
        return (k * H + r) * W + c

    def free(r: int, c: int) -> bool:
        return 0 <= r < H and 0 <= c < W and bool(passable[r, c])

    swept = {id(p): touched_cells(p["poses"], res) for p in doc["primitives"]}
    target = np.full((S, A), -1, dtype=np.int64)
    for k in range(K):
        for r in range(H):
            for c in range(W):
                if not passable[r, c]:
                    continue
                s = idx(k, r, c)
                for a, p in enumerate(per_heading[k]):
                    ok = all(free(r + dr, c + dc) for dr, dc in swept[id(p)])
                    if ok:
                        x, y, _ = p["poses"][-1]
                        target[s, a] = idx(p["end_angle_index"], r - _cell(y, res), c + _cell(x, res))
                if stay:
                    target[s, A - 1] = s
    term = np.zeros(S, dtype=bool)
    if goals is not None:
        term |= np.asarray(goals, dtype=bool).reshape(-1)
    if goal_cells is not None:
        term |= np.tile(np.asarray(goal_cells, dtype=bool).reshape(-1), K)
    valid = np.tile(passable.reshape(-1), K)
    # viability: repeatedly drop non-terminal poses whose every action leads off the states
    changed = True
    while changed:
        changed = False
        for s in range(S):
            if valid[s] and not term[s]:
                if not any(t >= 0 and valid[t] for t in target[s]):
                    valid[s] = False
                    changed = True
    available = np.zeros((S, A), dtype=bool)
    P = np.zeros((S, A, S))
    for s in range(S):
        if not valid[s] or term[s]:
            continue
        for a in range(A):
            t = target[s, a]
            if t >= 0 and valid[t]:
                available[s, a] = True
                P[s, a, t] = 1.0
    return DenseMDP(P, available, term & valid, valid)
