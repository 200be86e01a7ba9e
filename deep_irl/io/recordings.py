"""A robot's own recordings on its map -> a validated dataset (what ``deep-irl-data`` runs).

Recordings are CSV files of world x, y in metres (:func:`~deep_irl.io.recorded_paths.read_path_csv`;
a ``yaw`` / ``theta`` / ``heading`` column in radians is read when there is one), ROS 1 ``.bag``
files or ROS 2 bag folders (:func:`~deep_irl.io.bags.read_bag_poses`: a ``nav_msgs/Odometry`` or
``geometry_msgs/PoseStamped`` topic); every recording is put into the map frame with the same fixed
``transform`` (x, y, yaw of the recording frame in the map frame; identity by default).

* :func:`grid_dataset`: each recording snapped to cells and densified into single 8- (or 4-)
  connected moves (:func:`~deep_irl.io.recorded_paths.densify_cells`), a
  :class:`~deep_irl.data.GridDataset`.
* :func:`lattice_dataset`: each recording snapped to the least-cost primitive sequence of a
  primitive file (:func:`~deep_irl.io.bags.snap_to_lattice`, within ``tolerance_m``, default two
  cells), a :class:`~deep_irl.data.PoseLatticeDataset`; a CSV without yaw is taken to drive
  forwards at both ends (the heading of its first and last metre of travel).

With ``goal="last"`` each recording's last cell is its goal (one map entry per recording); a path
that reaches its goal cell before its end is **truncated** there (a goal ends a path). A recording that
cannot be used (a point off the map or in a wall, a segment through a wall, a drive the primitives
cannot follow within the tolerance) is refused (``invalid="error"``) or **left out**
(``invalid="drop"``). Every recording's outcome, with the reason, is in :attr:`Build.outcomes`.
"""

from __future__ import annotations

import glob
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deep_irl.data import GridDataset, PoseLatticeDataset
from deep_irl.io.bags import BagError, RecordedPoses, read_bag_poses, snap_to_lattice
from deep_irl.io.map_features import map_features
from deep_irl.io.recorded_paths import (
    RecordedPath,
    assemble_grid_dataset,
    densify_cells,
    goal_revisit,
    read_path_csv,
    snap_path,
)
from deep_irl.io.ros_map import OCCUPIED, RosMap, RosMapError, load_ros_map
from deep_irl.mdp.primitives import PrimitiveSet, wrap_angle

YAW_COLUMNS = ("yaw", "theta", "heading")
INVALID_RULES = ("error", "drop")
CSV_SUFFIXES = (".csv", ".txt")


@dataclass
class Recording:
    """One recording in the map frame: ``xy`` (L, 2) metres, ``yaw`` (L,) radians or None (a CSV
    without a yaw column), ``items`` (L,): where each point came from (CSV line or message
    number, ``unit``)."""

    xy: np.ndarray
    yaw: np.ndarray | None
    t: np.ndarray | None
    items: np.ndarray
    source: str
    unit: str
    topic: str = ""

    def as_path(self) -> RecordedPath:
        return RecordedPath(self.xy, self.t, self.items, self.source, self.unit)

    def as_poses(self, resolution: float) -> RecordedPoses:
        """The poses, with the yaw of a CSV without one taken from the direction of travel (the
        first and last ``resolution``-long stretch: the robot drove forwards there)."""
        yaw = self.yaw
        if yaw is None:
            yaw = np.zeros(len(self.xy))
            d = np.hypot(*(self.xy - self.xy[0]).T)
            i = int(np.argmax(d >= resolution)) if np.any(d >= resolution) else len(d) - 1
            yaw[0] = math.atan2(*(self.xy[i] - self.xy[0])[::-1])
            d = np.hypot(*(self.xy - self.xy[-1]).T)
            back = np.flatnonzero(d >= resolution)
            j = int(back[-1]) if len(back) else 0
            yaw[-1] = math.atan2(*(self.xy[-1] - self.xy[j])[::-1])
        t = self.t if self.t is not None else np.arange(len(self.xy), dtype=np.float64)
        return RecordedPoses(t, self.xy[:, 0], self.xy[:, 1], yaw, self.source, self.topic or "csv")


@dataclass
class Outcome:
    """What became of one recording: ``kept``, ``truncated`` (at its goal) or ``dropped``, with why."""

    source: str
    status: str
    points: int
    steps: int = 0
    reason: str = ""
    error_m: float | None = None


@dataclass
class Build:
    """A dataset built from recordings and what became of each recording."""

    dataset: GridDataset | PoseLatticeDataset
    outcomes: list[Outcome] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        return {s: sum(o.status == s for o in self.outcomes) for s in ("kept", "truncated", "dropped")}


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag`` file or a ROS 2 bag folder (``metadata.yaml`` inside)."""
    return (path.is_file() and path.suffix == ".bag") or (
        path.is_dir() and (path / "metadata.yaml").is_file()
    )


def find_recordings(entries: Sequence[str | os.PathLike]) -> list[Path]:
    """Recording paths from files, ROS 2 bag folders, folders of recordings (their CSV files, ROS 1
    bags and ROS 2 bag folders, sorted) and glob patterns, in the order given."""
    out: list[Path] = []
    for e in entries:
        s = os.path.expanduser(os.fspath(e))
        matches = sorted(glob.glob(s)) if any(ch in s for ch in "*?[") else [s]
        if not matches:
            raise RosMapError(f"{s}: no recording matches this pattern. Check the path.")
        for m in map(Path, matches):
            if m.is_dir() and not is_bag(m):
                found = sorted(p for p in m.iterdir() if p.suffix in CSV_SUFFIXES + (".bag",) or is_bag(p))
                if not found:
                    raise RosMapError(
                        f"{m}: a folder with no recordings (CSV files, .bag files, ROS 2 bag folders)."
                    )
                out += found
            elif not m.exists():
                raise RosMapError(f"{m}: no such recording (a CSV file, a ROS 1 .bag or a ROS 2 bag folder).")
            else:
                out.append(m)
    if not out:
        raise RosMapError("no recordings given. Pass at least one recorded drive.")
    return out


def read_recording(
    path: str | os.PathLike,
    topic: str | None = None,
    transform: Sequence[float] = (0.0, 0.0, 0.0),
    columns: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Recording:
    """One recording (module docstring) in the map frame."""
    p = Path(path)
    tx, ty, th = (float(v) for v in transform)
    if is_bag(p):
        poses = read_bag_poses(p, topic, (tx, ty, th), progress=progress)
        xy = np.stack([poses.x, poses.y], 1)
        return Recording(xy, poses.yaw, poses.t, np.arange(len(xy)), str(p), "message", poses.topic)
    rec = read_path_csv(p, columns)
    yaw = _csv_yaw(p, columns)
    c, s = math.cos(th), math.sin(th)
    xy = np.stack([tx + c * rec.xy[:, 0] - s * rec.xy[:, 1], ty + s * rec.xy[:, 0] + c * rec.xy[:, 1]], 1)
    return Recording(xy, None if yaw is None else wrap_angle(yaw + th), rec.t, rec.lines, rec.source, "line")


def _csv_yaw(path: Path, columns: Sequence[str] | None) -> np.ndarray | None:
    """The yaw column of a CSV with a header (``yaw``, ``theta`` or ``heading``), or None."""
    header = [c.lower() for c in columns] if columns is not None else None
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = [q.strip() for q in (s.split(",") if "," in s else s.replace(";", " ").split())]
            if header is None:
                try:
                    [float(q) for q in parts]
                except ValueError:
                    header = [q.lower() for q in parts]
                    continue
                return None  # no header: x, y [, t] only
            rows.append(parts)
    col = next((header.index(c) for c in YAW_COLUMNS if header and c in header), None)
    if col is None:
        return None
    return np.array([float(r[col]) for r in rows], dtype=np.float64)


@dataclass(frozen=True)
class Reading:
    """How recordings are read and the map's features computed (``deep-irl-data``'s settings):
    ``invalid`` (error | drop), the bag ``topic``, the fixed ``transform`` (x, y, yaw of the
    recording frame in the map frame), the CSV ``columns``, and the feature extraction of
    :func:`~deep_irl.io.map_features.map_features`."""

    invalid: str = "error"
    topic: str | None = None
    transform: Sequence[float] = (0.0, 0.0, 0.0)
    columns: Sequence[str] | None = None
    unknown_passable: bool = False
    lethal_threshold: int = OCCUPIED
    distance_clip: float | None = None
    extra_layers: Mapping[str, str | os.PathLike] | None = None
    occupancy_channel: bool = False

    def features(self) -> dict:
        """The map_features arguments (as the dataset's meta records them)."""
        return {
            "unknown_passable": bool(self.unknown_passable),
            "lethal_threshold": int(self.lethal_threshold),
            "distance_clip": None if self.distance_clip is None else float(self.distance_clip),
            "extra_layers": {k: os.fspath(v) for k, v in (self.extra_layers or {}).items()},
            "occupancy_channel": bool(self.occupancy_channel),
        }

    def read(self, path, progress: Callable[[str, int, int], None] | None = None):
        """One recording in the map frame."""
        return read_recording(path, self.topic, self.transform, self.columns, _bag_progress(progress, path))


def _starts_at_goal(rec) -> Outcome:
    """The outcome of a recording that starts in its own goal cell: nothing to learn from."""
    return Outcome(
        rec.source, "dropped", len(rec.xy), reason="it starts in its own goal cell (its last cell)"
    )


def _check_invalid(invalid: str) -> None:
    if invalid not in INVALID_RULES:
        raise ValueError(f"invalid must be one of {INVALID_RULES}, got {invalid!r}")


def grid_dataset(
    ros_map: RosMap | str | os.PathLike,
    recordings: Sequence[str | os.PathLike],
    reading: Reading = Reading(),
    *,
    goal: str | None = "last",
    connectivity: int = 8,
    progress: Callable[[str, int, int], None] | None = None,
) -> Build:
    """A :class:`GridDataset` of the recordings on ``ros_map`` (module docstring). ``progress(source,
    done, total)`` reports a bag's messages as they are read."""
    _check_invalid(reading.invalid)
    if not isinstance(ros_map, RosMap):
        ros_map = load_ros_map(ros_map)
    settings = reading.features()
    maps = map_features(ros_map, **settings)
    passable = maps[1]
    trajs, sources, outcomes = [], [], []
    for path in find_recordings(recordings):
        try:
            rec = reading.read(path, progress)
            cells = snap_path(ros_map, rec.as_path(), passable)
            cells = densify_cells(
                cells, passable, connectivity, where=rec.source, lines=rec.items, unit=rec.unit
            )
        except (RosMapError, BagError) as e:
            if reading.invalid == "error":
                raise
            outcomes.append(Outcome(str(path), "dropped", 0, reason=str(e)))
            continue
        outcome = Outcome(rec.source, "kept", len(rec.xy), len(cells))
        if goal is not None:
            k = goal_revisit(cells)
            if k == 0:
                outcomes.append(_starts_at_goal(rec))
                continue
            if k is not None:
                outcome.status, outcome.steps = "truncated", k + 1
                outcome.reason = (
                    f"it reaches its goal cell {tuple(int(v) for v in cells[-1])} at step {k} of {len(cells) - 1}; truncated "
                    "there (a path ends at its goal)"
                )
                cells = cells[: k + 1]
        trajs.append(cells)
        sources.append(rec.source)
        outcomes.append(outcome)
    if not trajs:
        raise RosMapError(
            f"{ros_map.yaml_path}: none of the recordings could be used ({_reasons(outcomes)})."
        )
    meta = {"recordings": _outcome_meta(outcomes), "transform": [float(v) for v in reading.transform]}
    ds = assemble_grid_dataset(ros_map, maps, settings, trajs, sources, goal, connectivity, meta)
    return Build(ds, outcomes)


def lattice_dataset(
    ros_map: RosMap | str | os.PathLike,
    recordings: Sequence[str | os.PathLike],
    primitives: PrimitiveSet,
    reading: Reading = Reading(),
    *,
    tolerance_m: float | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Build:
    """A :class:`PoseLatticeDataset` of the recordings on ``ros_map`` driven with ``primitives``
    (module docstring): each recording's last cell is its goal cell (any heading), one map entry
    per recording."""
    _check_invalid(reading.invalid)
    if not isinstance(ros_map, RosMap):
        ros_map = load_ros_map(ros_map)
    res = primitives.grid_resolution
    if abs(ros_map.resolution - res) > 1e-9:
        raise RosMapError(
            f"{ros_map.yaml_path}: the map's cells are {ros_map.resolution:g} m but {primitives.source} is for "
            f"{res:g} m cells. Use primitives made for the map's resolution (deep-irl-primitives "
            f"grid_resolution={ros_map.resolution:g}, or Nav2's generator)."
        )
    settings = reading.features()
    features, passable, names, units = map_features(ros_map, **settings)
    H, W = passable.shape
    paths, outcomes = [], []
    for path in find_recordings(recordings):
        try:
            rec = reading.read(path, progress)
            snapped = snap_to_lattice(
                rec.as_poses(res), passable, primitives, tuple(ros_map.origin_xy), tolerance_m
            )
        except (RosMapError, BagError) as e:
            if reading.invalid == "error":
                raise
            outcomes.append(Outcome(str(path), "dropped", 0, reason=str(e)))
            continue
        steps = snapped.steps
        outcome = Outcome(rec.source, "kept", len(rec.xy), len(steps), error_m=snapped.error_m)
        goal = (int(steps[-1, 1]), int(steps[-1, 2]))
        at_goal = [k for k in range(len(steps) - 1) if (int(steps[k, 1]), int(steps[k, 2])) == goal]
        if at_goal and at_goal[0] == 0:
            outcomes.append(_starts_at_goal(rec))
            continue
        if at_goal:
            k = at_goal[0]
            outcome.status, outcome.steps = "truncated", k + 1
            outcome.reason = f"it reaches its goal cell {goal} at pose {k} of {len(steps) - 1}; truncated there (a path ends at its goal)"
            steps = steps[: k + 1].copy()
            steps[-1, 3] = -1
        paths.append(steps)
        outcomes.append(outcome)
    if not paths:
        raise RosMapError(
            f"{ros_map.yaml_path}: none of the recordings could be used ({_reasons(outcomes)})."
        )
    goals = []
    for steps in paths:
        g = np.zeros((H, W), dtype=bool)
        g[steps[-1, 1], steps[-1, 2]] = True
        goals.append(g)
    n = len(paths)
    meta = {
        **ros_map.provenance(),
        **settings,
        "primitives": primitives.source,
        "primitives_sha256": primitives.sha256,
        "tolerance_m": 2.0 * res if tolerance_m is None else float(tolerance_m),
        "transform": [float(v) for v in reading.transform],
        "paths": [o.source for o in outcomes if o.status != "dropped"],
        "recordings": _outcome_meta(outcomes),
        "goal": "last",
        "map_entries": "one per path",
    }
    ds = PoseLatticeDataset(
        features=[features] * n,
        passable=[passable] * n,
        feature_names=names,
        primitives=primitives,
        paths=paths,
        traj_map=np.arange(n),
        goal_cells=goals,
        cell_size=np.full(n, res),
        origin=np.tile(ros_map.origin_xy, (n, 1)),
        feature_units=units,
        meta=meta,
        source=ros_map.yaml_path,
    )
    return Build(ds, outcomes)


def _bag_progress(progress, path: Path):
    if progress is None or not is_bag(path):
        return None
    return lambda done, total: progress(str(path), done, total)


def _outcome_meta(outcomes: Sequence[Outcome]) -> list[dict]:
    out = []
    for o in outcomes:
        d = {"source": o.source, "status": o.status, "points": o.points, "steps": o.steps}
        if o.reason:
            d["reason"] = o.reason
        if o.error_m is not None:
            d["snapping_error_m"] = round(float(o.error_m), 6)
        out.append(d)
    return out


def _reasons(outcomes: Sequence[Outcome]) -> str:
    return "; ".join(f"{o.source}: {o.reason}" for o in outcomes if o.status == "dropped")
