"""Motion primitives for car-like robots in the JSON format of Nav2's state lattice planner.

A file holds ``version``, ``lattice_metadata`` (``motion_model``, ``turning_radius`` m,
``grid_resolution`` m, ``num_of_headings``, ``heading_angles`` rad, ``number_of_trajectories``)
and ``primitives``: each with ``trajectory_id``, ``start_angle_index``, ``end_angle_index``,
``left_turn``, ``trajectory_radius``, ``trajectory_length``, ``arc_length``, ``straight_length``
(metres) and ``poses`` = [[x, y, yaw], ...] in metres relative to the start pose, the last pose on
a lattice point with the end heading.

Conventions (docs/car_lattice.md): x along columns (+c), y along rows upwards (-r), yaw 0 along +x,
counter-clockwise positive. A pose (x, y) relative to the start cell's centre lies in the cell
offset (dc, dr) = (round(x / res), -round(y / res)) (halves rounded away from zero). A primitive's
path is the polyline from the start cell's centre through its poses, in order; Nav2 writes poses
about one cell apart (0.0525 m on a 0.05 m grid), so a curve crosses cells between two poses that
neither pose lies in. Its *swept cells* (:func:`swept_cells`, the one rule that availability, the
reward's swept cost and every path projection use) are every cell a segment of that polyline
touches: the cells whose closed square the segment meets (a supercover traversal). A segment that
passes exactly through a cell corner sweeps all four cells at that corner, one that runs along a
cell edge the cells on both sides (conservative: a point robot on that line touches both, and a
grid diagonal needs both orthogonal neighbours free too). Its *trace* (:func:`trace_cells`) is the
cell path the polyline passes through, as single 8-connected moves (a diagonal move where it
crosses a corner), a subset of the swept cells: how a lattice path is drawn on a grid. A primitive
*reverses* when its first pose away from the start lies behind the start heading.

:func:`read_primitives` validates a file and fails with :class:`PrimitiveError` naming the file,
the item and the fix. :func:`generate_primitives` is deep-irl's own generator for a car with a
minimum turning radius (straights and arcs of radius >= R between lattice headings, each arc
followed or preceded by a straight so that it ends on a lattice point; optional reverse copies).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from datetime import date

import numpy as np

from deep_irl.errors import SettingError
from deep_irl.files import atomic_write

FORMAT_VERSION = 1.0
MOTION_MODELS = ("ackermann", "reeds_shepp", "omni", "diff")
#: Names of the primitive features phi(p) (the reward's learned penalties): 1 for a turn (end
#: heading != start heading), 1 for a reversing primitive, |heading change| in radians.
FEATURE_NAMES = ("turn", "reverse", "heading_change")
_META_KEYS = (
    "motion_model",
    "turning_radius",
    "grid_resolution",
    "num_of_headings",
    "heading_angles",
    "number_of_trajectories",
)
_PRIM_KEYS = (
    "trajectory_id",
    "start_angle_index",
    "end_angle_index",
    "left_turn",
    "trajectory_radius",
    "trajectory_length",
    "arc_length",
    "straight_length",
    "poses",
)


class PrimitiveError(ValueError):
    """A primitive file is invalid; the message names the file, the item and the fix."""


def pose_cell(x: np.ndarray, y: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell offsets (dr, dc) of poses (x, y) in metres relative to the start cell's centre."""
    qx = np.round(np.asarray(x, dtype=np.float64) / resolution, 9)  # 0.4999999999 is 0.5
    qy = np.round(np.asarray(y, dtype=np.float64) / resolution, 9)
    dc = np.sign(qx) * np.floor(np.abs(qx) + 0.5)
    dr = -np.sign(qy) * np.floor(np.abs(qy) + 0.5)
    return dr.astype(np.int64), dc.astype(np.int64)


#: Tolerance of the swept-cell rule, in cells: a segment within it of a cell's square touches the
#: cell (poses are rounded to 1e-9 cells first, so decimal files land exactly on edges and corners).
TOUCH_EPS = 1e-9


def _cell_units(xy: np.ndarray, resolution: float) -> np.ndarray:
    """Poses (x, y) metres -> (row, col) in cells relative to the start cell's centre, rounded to
    1e-9 cells (0.15 / 0.05 is 3, not 2.9999999999999996)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.round(np.stack([-xy[:, 1], xy[:, 0]], 1) / resolution, 9) + 0.0  # + 0.0: no -0.0


def _segment_touches(a: np.ndarray, b: np.ndarray) -> list[tuple[float, float, int, int]]:
    """(t_enter, t_exit, row, col) of every cell whose closed square [i - 1/2, i + 1/2] x
    [j - 1/2, j + 1/2] (grown by TOUCH_EPS) the segment a -> b (row, col cell units) meets:
    Liang-Barsky clipping of the segment against each square of its bounding box."""
    d = b - a
    lo = np.floor(np.minimum(a, b) + 0.5 - TOUCH_EPS).astype(int)
    hi = np.floor(np.maximum(a, b) + 0.5 + TOUCH_EPS).astype(int)
    out = []
    for i in range(lo[0] - 1, hi[0] + 2):
        for j in range(lo[1] - 1, hi[1] + 2):
            t0, t1 = 0.0, 1.0
            for axis, centre in ((0, i), (1, j)):
                low, high = centre - 0.5 - TOUCH_EPS, centre + 0.5 + TOUCH_EPS
                if abs(d[axis]) < 1e-15:
                    if not low <= a[axis] <= high:
                        t0, t1 = 1.0, 0.0
                    continue
                ta, tb = (low - a[axis]) / d[axis], (high - a[axis]) / d[axis]
                t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 <= t1:
                out.append((t0, t1, i, j))
    return out


def _polyline(poses: np.ndarray, resolution: float) -> np.ndarray:
    """The primitive's path in (row, col) cell units: the start cell's centre, then its poses."""
    return np.vstack([[0.0, 0.0], _cell_units(np.asarray(poses)[:, :2], resolution)])


def swept_cells(poses: np.ndarray, resolution: float) -> np.ndarray:
    """The cells (n, 2) (dr, dc) a primitive sweeps: every cell a segment of its path (the start
    cell's centre, then ``poses`` [[x, y, yaw], ...] metres) touches (module docstring), each once,
    in the order the path first touches them, the end pose's cell last."""
    pts = _polyline(poses, resolution)
    seen: dict[tuple[int, int], None] = {}
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        for _, _, i, j in sorted(_segment_touches(a, b), key=lambda e: (e[0], e[1], e[2], e[3])):
            seen.setdefault((i, j), None)
    end = tuple(int(v) for v in np.round(pose_cell(*np.asarray(poses)[-1, :2], resolution)))
    seen.pop(end, None)
    seen[end] = None
    return np.array(list(seen), dtype=np.int64).reshape(-1, 2)


def trace_cells(poses: np.ndarray, resolution: float) -> np.ndarray:
    """The cell path (n, 2) (dr, dc) a primitive's path passes through, start cell first, end cell
    last, each step one 8-connected move (a diagonal one where the path crosses a cell corner):
    between two consecutive crossings of cell edges the path lies in one cell (the cell of that
    stretch's midpoint, halves rounded away from zero as for poses)."""
    pts = _polyline(poses, resolution)
    out = [(0, 0)]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        d = b - a
        ts = [0.0, 1.0]
        for axis in (0, 1):
            if abs(d[axis]) < 1e-15:
                continue
            lo, hi = sorted((a[axis], b[axis]))
            k = np.arange(np.ceil(lo - 0.5), np.floor(hi - 0.5) + 1) + 0.5  # edges between them
            ts += [float(t) for t in (k - a[axis]) / d[axis] if 0.0 < t < 1.0]
        ts = np.unique(np.round(ts, 12))
        for t in (ts[:-1] + ts[1:]) / 2:
            q = np.round(a + t * d, 9)
            cell = tuple(int(v) for v in np.sign(q) * np.floor(np.abs(q) + 0.5))
            if cell != out[-1]:
                out.append(cell)
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle in (-pi, pi]."""
    return -((-np.asarray(a) + np.pi) % (2 * np.pi) - np.pi)


@dataclass
class Primitive:
    """One motion primitive (the file's fields; lengths in metres, poses (L, 3))."""

    trajectory_id: int
    start_angle_index: int
    end_angle_index: int
    left_turn: bool
    trajectory_radius: float
    trajectory_length: float
    arc_length: float
    straight_length: float
    poses: np.ndarray

    def to_json(self) -> dict:
        return {
            "trajectory_id": int(self.trajectory_id),
            "start_angle_index": int(self.start_angle_index),
            "end_angle_index": int(self.end_angle_index),
            "left_turn": bool(self.left_turn),
            "trajectory_radius": float(self.trajectory_radius),
            "trajectory_length": float(self.trajectory_length),
            "arc_length": float(self.arc_length),
            "straight_length": float(self.straight_length),
            "poses": [[round(float(v), 9) for v in p] for p in self.poses],
        }


@dataclass
class PrimitiveSet:
    """A validated primitive file and what the lattice needs from it.

    Attributes:
        motion_model, turning_radius, grid_resolution, heading_angles: the file's metadata.
        primitives: in file order. A primitive's *action index* is its rank among the primitives
            with its start heading, in file order (0, 1, ...).
        source: where it came from (for messages); ``sha256``: of the file's bytes (or of the
            canonical JSON for an in-memory set).
    """

    motion_model: str
    turning_radius: float
    grid_resolution: float
    heading_angles: np.ndarray
    primitives: list[Primitive]
    version: float = FORMAT_VERSION
    source: str = "<memory>"
    sha256: str = ""
    extra_meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.heading_angles = np.asarray(self.heading_angles, dtype=np.float64)
        K = self.n_headings
        P = len(self.primitives)
        self.start = np.array([p.start_angle_index for p in self.primitives], dtype=np.int64)
        self.end = np.array([p.end_angle_index for p in self.primitives], dtype=np.int64)
        counts = np.bincount(self.start, minlength=K) if P else np.zeros(K, dtype=np.int64)
        self.max_per_heading = int(counts.max()) if P else 0
        # table[k, a] = primitive index of action a at heading k (-1: none)
        self.table = np.full((K, max(self.max_per_heading, 1)), -1, dtype=np.int64)
        self.action = np.zeros(P, dtype=np.int64)
        seen = np.zeros(K, dtype=np.int64)
        for i, k in enumerate(self.start.tolist()):
            self.table[k, seen[k]] = i
            self.action[i] = seen[k]
            seen[k] += 1
        # (n_i, 2) (dr, dc): the cells each primitive sweeps (end cell last) and its cell path
        self.swept: list[np.ndarray] = [swept_cells(p.poses, self.grid_resolution) for p in self.primitives]
        self.trace: list[np.ndarray] = [trace_cells(p.poses, self.grid_resolution) for p in self.primitives]
        self.end_offset = np.array(
            [pose_cell(p.poses[-1, 0], p.poses[-1, 1], self.grid_resolution) for p in self.primitives],
            dtype=np.int64,
        ).reshape(P, 2)
        self.length_cells = np.array([p.trajectory_length for p in self.primitives]) / self.grid_resolution
        self.reverse = np.array([_reverses(p, self.heading_angles) for p in self.primitives], dtype=bool)
        dtheta = wrap_angle(self.heading_angles[self.end] - self.heading_angles[self.start])
        self.features = np.stack(
            [(self.end != self.start).astype(np.float64), self.reverse.astype(np.float64), np.abs(dtheta)], 1
        ).reshape(P, len(FEATURE_NAMES))
        if not self.sha256:
            self.sha256 = hashlib.sha256(self.dumps().encode()).hexdigest()

    @property
    def n_headings(self) -> int:
        return len(self.heading_angles)

    def __len__(self) -> int:
        return len(self.primitives)

    def __repr__(self) -> str:
        return (
            f"PrimitiveSet({self.source!r}: {self.motion_model}, {self.n_headings} headings, "
            f"{len(self)} primitives, R={self.turning_radius} m, res={self.grid_resolution} m)"
        )

    @property
    def margin(self) -> int:
        """The largest |offset| of any swept cell (cells)."""
        return int(max((np.abs(s).max() for s in self.swept), default=0))

    def collinear_features(self) -> dict:
        """Which primitive features the data cannot tell apart, over this file's primitives:
        ``{"folded": {name: (into, ratio)}, "absent": [names]}``. A feature equal to ``ratio`` times
        an earlier one on every primitive is folded into it (8 headings: every turn changes the
        heading by pi/4, so heading_change = 0.785 x turn and only w_turn + 0.785 w_heading_change,
        the cost of one turn, is learned); a feature no primitive has (reverse, in a forward-only
        file) is absent."""
        F = self.features
        absent = [n for j, n in enumerate(FEATURE_NAMES) if not np.any(F[:, j])]
        folded: dict[str, tuple[str, float]] = {}
        for j, name in enumerate(FEATURE_NAMES):
            if name in absent:
                continue
            for i in range(j):
                if FEATURE_NAMES[i] in absent or FEATURE_NAMES[i] in folded:
                    continue
                base = F[:, i]
                ratio = float(F[:, j] @ base / (base @ base))
                if ratio > 0 and np.allclose(F[:, j], ratio * base, rtol=1e-9, atol=1e-9):
                    folded[name] = (FEATURE_NAMES[i], ratio)
                    break
        return {"folded": folded, "absent": absent}

    def penalty_costs(self, weights: dict[str, float]) -> dict[str, float]:
        """The learned penalties ``weights`` (by feature name) as the costs the data identifies
        (:meth:`collinear_features`): folded features added into the one they follow (``turn``:
        the cost of one turn, heading change included), absent ones left out. The planner's cost
        w . phi(p) of every primitive is unchanged."""
        info = self.collinear_features()
        out = {
            n: float(weights[n]) for n in FEATURE_NAMES if n not in info["absent"] and n not in info["folded"]
        }
        for name, (into, ratio) in info["folded"].items():
            out[into] += ratio * float(weights[name])
        return out

    def to_json(self) -> dict:
        return {
            "version": self.version,
            "date_generated": self.extra_meta.get("date_generated", str(date.today())),
            "lattice_metadata": {
                "motion_model": self.motion_model,
                "turning_radius": float(self.turning_radius),
                "grid_resolution": float(self.grid_resolution),
                **{k: v for k, v in self.extra_meta.items() if k != "date_generated"},
                "num_of_headings": self.n_headings,
                "heading_angles": [float(a) for a in self.heading_angles],
                "number_of_trajectories": len(self),
            },
            "primitives": [p.to_json() for p in self.primitives],
        }

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1)

    def save(self, path: str | os.PathLike) -> None:
        """Write the set as a Nav2-format JSON file (atomically)."""
        text = self.dumps()
        with atomic_write(path) as tmp, open(tmp, "w") as f:
            f.write(text)


def _reverses(p: Primitive, headings: np.ndarray) -> bool:
    th = headings[p.start_angle_index]
    d = p.poses[:, :2]
    moved = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > 1e-9)
    if not len(moved):
        return False
    x, y = d[moved[0]]
    return bool(x * math.cos(th) + y * math.sin(th) < 0)


# ---------------------------------------------------------------------- reading and validation
def read_primitives(path: str | os.PathLike) -> PrimitiveSet:
    """Read and validate a primitive file (Nav2's lattice format)."""
    name = os.fspath(path)
    if not os.path.exists(name):
        raise PrimitiveError(f"{name}: no such file. Write one with deep-irl-primitives or check the path.")
    raw = open(name, "rb").read()
    try:
        doc = json.loads(raw)
    except json.JSONDecodeError as e:
        raise PrimitiveError(f"{name}: not valid JSON ({e}). Re-create the file.") from e
    out = parse_primitives(doc, name)
    out.sha256 = hashlib.sha256(raw).hexdigest()
    return out


def parse_primitives(doc: dict, source: str = "<memory>") -> PrimitiveSet:
    """Validate a primitive document (the parsed JSON) and build a :class:`PrimitiveSet`."""

    def fail(what: str, fix: str) -> None:
        raise PrimitiveError(f"{source}: {what}. {fix}")

    if not isinstance(doc, dict):
        fail(
            "the top level is not a JSON object",
            "Use Nav2's lattice format (version, lattice_metadata, primitives).",
        )
    for key in ("version", "lattice_metadata", "primitives"):
        if key not in doc:
            fail(
                f"missing top-level key {key!r}",
                "Use Nav2's lattice format (version, lattice_metadata, primitives).",
            )
    meta = doc["lattice_metadata"]
    if not isinstance(meta, dict):
        fail("lattice_metadata is not an object", "Give the lattice's metadata as a JSON object.")
    for key in _META_KEYS:
        if key not in meta:
            fail(f"lattice_metadata lacks {key!r}", f"Add {key!r} (see docs/car_lattice.md).")
    if meta["motion_model"] not in MOTION_MODELS:
        fail(f"motion_model is {meta['motion_model']!r}", f"Use one of {MOTION_MODELS}.")
    for key in ("turning_radius", "grid_resolution"):
        v = meta[key]
        if not _is_num(v) or v < 0 or (key == "grid_resolution" and v == 0):
            fail(f"lattice_metadata.{key} is {v!r}", "Give a positive number of metres.")
    res = float(meta["grid_resolution"])
    K = meta["num_of_headings"]
    angles = meta["heading_angles"]
    if not isinstance(K, int) or K < 1:
        fail(f"num_of_headings is {K!r}", "Give a positive integer.")
    if not isinstance(angles, list) or len(angles) != K or not all(_is_num(a) for a in angles):
        fail(
            f"heading_angles must be {K} numbers (num_of_headings)", "List one angle in radians per heading."
        )
    angles = np.asarray(angles, dtype=np.float64)
    if len(np.unique(np.round(wrap_angle(angles), 9))) != K:
        fail("heading_angles repeat an angle", "Give K distinct headings.")
    prims = doc["primitives"]
    if not isinstance(prims, list) or not prims:
        fail("primitives is not a non-empty list", "Add the primitives.")
    if meta["number_of_trajectories"] != len(prims):
        fail(
            f"number_of_trajectories is {meta['number_of_trajectories']!r} but the file holds {len(prims)} primitives",
            "Make them agree.",
        )
    out, ids = [], set()
    for i, p in enumerate(prims):
        where = f"primitive {i}"

        def bad(what: str, fix: str, where=where) -> None:
            fail(f"{where}: {what}", fix)

        if not isinstance(p, dict):
            bad("is not an object", "Give each primitive as a JSON object.")
        missing = [k for k in _PRIM_KEYS if k not in p]
        if missing:
            bad(f"lacks {missing}", "Give every field of Nav2's format.")
        tid = p["trajectory_id"]
        if not isinstance(tid, int) or tid in ids:
            bad(f"trajectory_id {tid!r} is not a new integer", "Number the primitives uniquely.")
        ids.add(tid)
        for key in ("start_angle_index", "end_angle_index"):
            v = p[key]
            if not isinstance(v, int) or not 0 <= v < K:
                bad(f"{key} is {v!r}, outside 0..{K - 1}", "Use an index into heading_angles.")
        if not isinstance(p["left_turn"], bool):
            bad(f"left_turn is {p['left_turn']!r}", "Use true or false.")
        for key in ("trajectory_radius", "trajectory_length", "arc_length", "straight_length"):
            if not _is_num(p[key]) or p[key] < 0:
                bad(f"{key} is {p[key]!r}", "Give a non-negative number of metres.")
        poses = p["poses"]
        if (
            not isinstance(poses, list)
            or not poses
            or not all(isinstance(q, list) and len(q) == 3 and all(_is_num(v) for v in q) for q in poses)
        ):
            bad(
                "poses must be a non-empty list of [x, y, yaw] numbers",
                "Give the poses in metres and radians.",
            )
        poses = np.asarray(poses, dtype=np.float64)
        ex, ey, eyaw = poses[-1]
        if abs(ex / res - round(ex / res)) > 1e-4 or abs(ey / res - round(ey / res)) > 1e-4:
            bad(
                f"the last pose ({ex:g}, {ey:g}) is not on a lattice point of resolution {res:g} m",
                "End every primitive on a cell centre.",
            )
        if abs(wrap_angle(eyaw - angles[p["end_angle_index"]])) > 1e-3:
            bad(
                f"the last pose's yaw {eyaw:.6g} is not heading_angles[{p['end_angle_index']}] = "
                f"{angles[p['end_angle_index']]:.6g}",
                "End every primitive at its end heading.",
            )
        if round(ex / res) == 0 and round(ey / res) == 0 and p["start_angle_index"] == p["end_angle_index"]:
            bad("ends where it starts", "Remove it (use the MDP's stay action for waiting).")
        out.append(
            Primitive(
                int(tid),
                int(p["start_angle_index"]),
                int(p["end_angle_index"]),
                bool(p["left_turn"]),
                float(p["trajectory_radius"]),
                float(p["trajectory_length"]),
                float(p["arc_length"]),
                float(p["straight_length"]),
                poses,
            )
        )
    extra = {k: v for k, v in meta.items() if k not in _META_KEYS}
    if "date_generated" in doc:
        extra["date_generated"] = doc["date_generated"]
    return PrimitiveSet(
        str(meta["motion_model"]),
        float(meta["turning_radius"]),
        res,
        angles,
        out,
        version=float(doc["version"]) if _is_num(doc["version"]) else FORMAT_VERSION,
        source=source,
        extra_meta=extra,
    )


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


# ---------------------------------------------------------------------- generation
def lattice_directions(n_headings: int) -> list[tuple[int, int]]:
    """Integer (x, y) directions of the lattice headings: 8 (multiples of 45 degrees) or 16 (also
    the (2, 1)-type directions), counter-clockwise from +x. Straights along them end on cells."""
    if n_headings == 8:
        base = [(1, 0), (1, 1)]
    elif n_headings == 16:
        base = [(1, 0), (2, 1), (1, 1), (1, 2)]
    else:
        raise SettingError("headings", n_headings, "8 or 16")
    out = []
    for q in range(4):  # rotate by 90 degrees: (x, y) -> (-y, x)
        for x, y in base:
            for _ in range(q):
                x, y = -y, x
            out.append((x, y))
    return out


def _turn(theta0: float, delta: float, end: np.ndarray, radius_min: float):
    """The shortest arc (radius >= radius_min) + straight (or straight + arc) from the origin at
    heading theta0 to ``end`` (x, y) with heading theta0 + delta; None when impossible.

    Returns (radius, straight before, straight after)."""
    c, s = math.cos(-theta0), math.sin(-theta0)
    px, py = c * end[0] - s * end[1], s * end[0] + c * end[1]  # in the start frame
    sgn = 1.0 if delta > 0 else -1.0
    a = np.array([math.sin(abs(delta)), sgn * (1 - math.cos(delta))])  # arc displacement per metre of radius
    u0 = np.array([1.0, 0.0])
    u1 = np.array([math.cos(delta), math.sin(delta)])
    best = None
    for first_straight in (False, True):
        M = np.stack([u0, a], 1) if first_straight else np.stack([a, u1], 1)
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        sol = np.linalg.solve(M, np.array([px, py]))
        straight, radius = (sol[0], sol[1]) if first_straight else (sol[1], sol[0])
        if straight < -1e-9 or radius < radius_min - 1e-9:
            continue
        length = max(straight, 0.0) + radius * abs(delta)
        if best is None or length < best[0]:
            best = (
                length,
                radius,
                max(straight, 0.0) if first_straight else 0.0,
                0.0 if first_straight else max(straight, 0.0),
            )
    return None if best is None else best[1:]


def _sample(
    theta0: float, delta: float, radius: float, s_before: float, s_after: float, step: float, reverse: bool
):
    """Poses (L, 3) along straight s_before, arc (radius, delta), straight s_after; the last is exact."""
    arc = radius * abs(delta)
    total = s_before + arc + s_after
    n = max(1, int(math.ceil(total / step)))
    out = []
    sgn = 1.0 if delta > 0 else -1.0
    for i in range(1, n + 1):
        d = total * i / n
        if d <= s_before:
            x, y, th = d, 0.0, 0.0
        elif d <= s_before + arc:
            phi = (d - s_before) / radius if radius > 0 else 0.0
            x, y, th = s_before + radius * math.sin(phi), sgn * radius * (1 - math.cos(phi)), sgn * phi
        else:
            e = d - s_before - arc
            x = s_before + radius * math.sin(abs(delta)) + e * math.cos(delta)
            y = sgn * radius * (1 - math.cos(delta)) + e * math.sin(delta)
            th = delta
        out.append((x, y, th))
    poses = np.array(out)
    c, s = math.cos(theta0), math.sin(theta0)
    xy = poses[:, :2] @ np.array([[c, s], [-s, c]])
    yaw = theta0 + poses[:, 2]
    if reverse:  # driven backwards with the opposite steering: the forward path mirrored through the start
        xy = -xy
    return np.column_stack([xy, wrap_angle(yaw)])


def generate_primitives(
    n_headings: int = 16,
    turning_radius: float = 1.0,
    grid_resolution: float = 0.5,
    *,
    turns: tuple[int, ...] = (1,),
    reverse: bool = False,
    reverse_turns: bool = True,
    search_cells: int = 12,
) -> PrimitiveSet:
    """deep-irl's car primitives: per heading a straight to the next lattice point along it, then
    for each ``j`` in ``turns`` a left and a right turn to heading k +- j: the shortest arc of
    radius >= ``turning_radius`` plus a straight (before or after the arc) that ends on a cell
    centre within ``search_cells`` of the start. ``reverse`` adds backwards copies of the straight
    (and, with ``reverse_turns``, of the turns): the forward path mirrored through the start,
    driven backwards with the same heading change. Poses are sampled every half cell or closer. Motion model: ``ackermann`` (forward only)
    or ``reeds_shepp`` (with reverse)."""
    for name, v in (("turning_radius", turning_radius), ("grid_resolution", grid_resolution)):
        if not v > 0:
            raise SettingError(name, v, "a number > 0 (metres)")
    dirs = lattice_directions(n_headings)
    angles = np.array([math.atan2(y, x) for x, y in dirs])
    res = float(grid_resolution)
    step = 0.5 * res
    prims: list[Primitive] = []
    span = np.arange(-search_cells, search_cells + 1)
    cand = np.stack(np.meshgrid(span, span, indexing="ij"), -1).reshape(-1, 2) * res

    def add(k: int, k_end: int, radius: float, s0: float, s1: float, delta: float, back: bool) -> None:
        poses = _sample(angles[k], delta, radius, s0, s1, step, back)
        poses[-1, 2] = wrap_angle(angles[k_end])
        arc = radius * abs(delta)
        prims.append(
            Primitive(
                len(prims),
                k,
                k_end,
                bool(delta > 0),
                float(radius),
                float(s0 + s1 + arc),
                float(arc),
                float(s0 + s1),
                poses,
            )
        )

    for back in (False, True) if reverse else (False,):
        for k in range(n_headings):
            dx, dy = dirs[k]
            add(k, k, 0.0, math.hypot(dx, dy) * res, 0.0, 0.0, back)
            if back and not reverse_turns:
                continue
            for j in turns:
                for side in (1, -1):
                    k_end = (k + side * j) % n_headings
                    delta = float(wrap_angle(angles[k_end] - angles[k]))
                    best = None
                    for end in cand:
                        if np.hypot(*end) < 1e-9:
                            continue
                        sol = _turn(angles[k], delta, end, turning_radius)
                        if sol is None:
                            continue
                        length = sol[1] + sol[2] + sol[0] * abs(delta)
                        if best is None or length < best[0] - 1e-9:
                            best = (length, sol)
                    if best is None:
                        raise SettingError(
                            "search_cells",
                            search_cells,
                            "a larger search",
                            f"no lattice point within {search_cells} cells ends a turn {k} -> {k_end} with "
                            f"radius >= {turning_radius} m",
                        )
                    radius, s0, s1 = best[1]
                    add(k, k_end, radius, s0, s1, delta, back)
    return PrimitiveSet(
        "reeds_shepp" if reverse else "ackermann",
        float(turning_radius),
        res,
        angles,
        prims,
        source="<generated>",
        extra_meta={"date_generated": str(date.today())},
    )
