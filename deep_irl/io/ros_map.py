"""ROS map_server maps and recorded paths in, :class:`~deep_irl.data.GridDataset` out.

A ROS map is a YAML file (``image``, ``resolution``, ``origin: [x, y, yaw]``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode``: trinary (default) / scale / raw) and an
image (.pgm, .png, ... read with PIL; a relative path is relative to the YAML's folder).
:func:`load_ros_map` turns them into occupancy values exactly as Nav2's ``map_io`` does
(GraphicsMagick Q16 arithmetic included):

* every 8-bit sample v becomes the 16-bit quantum 257 v (16-bit images are used as they are);
  the pixel's shade is ``floor(mean(R, G, B[, A])) / 65535`` (a grey image has R = G = B). The
  alpha channel joins the mean **only in trinary mode** (map_server's historical behaviour: an
  opaque RGBA pixel looks brighter than its RGB); scale and raw ignore it in the mean;
* ``occ = shade`` with ``negate`` true, else ``1 - shade``;
* trinary: 100 (occupied) if ``occ > occupied_thresh``, 0 (free) if ``occ < free_thresh``,
  else -1 (unknown);
* scale: -1 if the pixel is not fully opaque, 100 / 0 by the same thresholds, else
  ``rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100)``;
* raw: ``round(255 * shade)`` (the grey value; ``negate`` is ignored, as in Nav2) if it lies in
  0..100, else -1.

Row 0 of the image is the top of the map (largest y). Cell (row, col) covers
``x in [ox + col * res, ox + (col + 1) * res)`` and
``y in [oy + (H - 1 - row) * res, oy + (H - row) * res)``, where ``(ox, oy)`` is the YAML origin:
the world position of the lower-left corner of the map, the same convention as
``GridDataset.origin``. The origin's yaw is kept but, like Nav2's costmaps, not used.

Recorded paths are CSV files of world coordinates (see :func:`read_path_csv`); they are snapped
to cells and densified into valid single moves (:func:`densify_cells`). :func:`ros_map_dataset`
builds a validated :class:`~deep_irl.data.GridDataset`. Every problem raises
:class:`RosMapError` with the file, the item and the fix. docs/ros_maps.md has the details.
"""

from __future__ import annotations

import contextlib
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import yaml
from PIL import Image
from scipy.ndimage import distance_transform_edt

from deep_irl.data.dataset import DatasetError, GridDataset
from deep_irl.mdp.moves import corner_free

MODES = ("trinary", "scale", "raw")
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
OCCUPIED = 100
FREE = 0
UNKNOWN = -1
QUANTUM_MAX = 65535  # GraphicsMagick Q16, as Nav2 is built on Ubuntu
TIME_COLUMNS = ("t", "time", "stamp", "timestamp", "sec", "secs")
GOAL_MODES = ("last", "shared", None)
# Images larger than this many pixels are refused before decoding (PIL's decompression-bomb
# limit; pass max_pixels= to read a genuine larger map).
MAX_PIXELS = Image.MAX_IMAGE_PIXELS or 89_478_485


class RosMapError(DatasetError):
    """A ROS map, layer or path file is invalid; the message names the file, the item and the fix."""


# ---------------------------------------------------------------------- the map
@dataclass
class RosMap:
    """An occupancy grid read from a map_server YAML + image.

    Attributes:
        occupancy: int8 (H, W), row 0 = top of the map: 0..100 occupancy, -1 unknown.
        resolution: metres per cell.
        origin: (x, y, yaw): world pose of the lower-left corner of the map (yaw unused).
        mode, negate, occupied_thresh, free_thresh: the YAML's loading parameters.
        yaml_path, image_path: where the map came from.
    """

    occupancy: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    mode: str = "trinary"
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25
    yaml_path: str = "<memory>"
    image_path: str = "<memory>"
    extra: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.occupancy.shape)  # type: ignore[return-value]

    @property
    def origin_xy(self) -> np.ndarray:
        return np.array(self.origin[:2], dtype=np.float64)

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) in metres -> (row, col); see :func:`world_to_cell`."""
        return world_to_cell(x, y, self.resolution, self.origin_xy, self.shape)

    def cell_to_world(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) -> world (x, y) of the cell centre in metres."""
        return cell_to_world(row, col, self.resolution, self.origin_xy, self.shape)

    def passable(self, unknown_passable: bool = False, lethal_threshold: int = OCCUPIED) -> np.ndarray:
        """bool (H, W): cells with ``0 <= occupancy < lethal_threshold`` (the free cells of a trinary
        map; intermediate scale/raw values count as passable, as in Nav2's costmap), plus the
        unknown cells when ``unknown_passable``."""
        occ = self.occupancy.astype(np.int16)
        ok = (occ >= 0) & (occ < lethal_threshold)
        if unknown_passable:
            ok |= occ == UNKNOWN
        return ok


def load_ros_map(yaml_path: str | os.PathLike, max_pixels: int | None = None) -> RosMap:
    """Read a map_server YAML and its image into a :class:`RosMap` (Nav2 ``map_io`` semantics).

    ``max_pixels``: refuse a larger image before decoding it (default :data:`MAX_PIXELS`)."""
    yaml_path = os.fspath(yaml_path)
    params = read_map_yaml(yaml_path)
    image = params["image"]
    rgb, alpha = read_image_quanta(image, what="map image", owner=yaml_path, max_pixels=max_pixels)
    occupancy = occupancy_from_quanta(
        rgb, alpha, params["mode"], params["negate"], params["occupied_thresh"], params["free_thresh"]
    )
    if params["origin"][2] != 0.0:
        warnings.warn(
            f"{yaml_path}: origin yaw {params['origin'][2]} is ignored (as by Nav2's costmaps); "
            "world <-> cell conversions assume an axis-aligned map.",
            stacklevel=2,
        )
    return RosMap(
        occupancy=occupancy,
        resolution=params["resolution"],
        origin=params["origin"],
        mode=params["mode"],
        negate=params["negate"],
        occupied_thresh=params["occupied_thresh"],
        free_thresh=params["free_thresh"],
        yaml_path=yaml_path,
        image_path=image,
        extra=params["extra"],
    )


def read_map_yaml(yaml_path: str | os.PathLike) -> dict:
    """Parse and check a map_server YAML. Returns a dict with ``image`` (resolved path),
    ``resolution``, ``origin`` (x, y, yaw), ``negate`` (bool), ``occupied_thresh``,
    ``free_thresh``, ``mode`` and ``extra`` (the other keys)."""
    name = os.fspath(yaml_path)
    if not os.path.isfile(name):
        raise RosMapError(f"{name}: no such map YAML file. Check the path.")
    try:
        with open(name, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise RosMapError(f"{name}: not valid YAML ({e}). Fix the syntax of the map file.") from e
    except UnicodeDecodeError as e:
        raise RosMapError(f"{name}: not a text YAML file ({e}). Pass the map's .yaml, not its image.") from e
    if not isinstance(doc, Mapping):
        raise RosMapError(
            f"{name}: a map YAML must be a mapping of keys (image, resolution, origin, ...), "
            f"got {type(doc).__name__}. Write it as map_server's map_saver does."
        )
    missing = [k for k in REQUIRED_KEYS if k not in doc]
    if missing:
        raise RosMapError(
            f"{name}: missing keys {missing}. map_server requires {list(REQUIRED_KEYS)}; "
            "typical values: negate: 0, occupied_thresh: 0.65, free_thresh: 0.25."
        )
    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise RosMapError(f"{name}: 'image' must be a non-empty file name, got {image!r}. Fix it.")
    if not os.path.isabs(image):
        image = os.path.join(os.path.dirname(os.path.abspath(name)), image)

    def number(key: str) -> float:
        v = doc[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise RosMapError(f"{name}: '{key}' must be a finite number, got {v!r}. Fix it.")
        return float(v)

    resolution = number("resolution")
    if resolution <= 0:
        raise RosMapError(f"{name}: 'resolution' is {resolution}; it must be > 0 metres per pixel. Fix it.")
    origin = doc["origin"]
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin)
        or not all(math.isfinite(v) for v in origin)
    ):
        raise RosMapError(f"{name}: 'origin' must be [x, y, yaw] (3 finite numbers), got {origin!r}. Fix it.")
    negate = doc["negate"]
    if isinstance(negate, bool):
        negate = bool(negate)
    elif isinstance(negate, int) and negate in (0, 1):
        negate = bool(negate)
    else:
        raise RosMapError(f"{name}: 'negate' must be 0 or 1 (or true/false), got {negate!r}. Fix it.")
    occ_th = number("occupied_thresh")
    free_th = number("free_thresh")
    if not 0.0 <= free_th <= occ_th <= 1.0:
        raise RosMapError(
            f"{name}: thresholds free_thresh={free_th}, occupied_thresh={occ_th} must satisfy "
            "0 <= free_thresh <= occupied_thresh <= 1. Fix them."
        )
    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in MODES:
        raise RosMapError(f"{name}: unknown mode {mode!r}. Use one of {list(MODES)} (default trinary).")
    mode = mode.lower()
    if mode == "scale" and free_th == occ_th:
        raise RosMapError(
            f"{name}: scale mode needs free_thresh < occupied_thresh (both are {occ_th}). Fix them."
        )
    known = set(REQUIRED_KEYS) | {"mode"}
    return {
        "image": image,
        "resolution": resolution,
        "origin": (float(origin[0]), float(origin[1]), float(origin[2])),
        "negate": negate,
        "occupied_thresh": occ_th,
        "free_thresh": free_th,
        "mode": mode,
        "extra": {k: v for k, v in doc.items() if k not in known},
    }


@contextlib.contextmanager
def _own_pixel_limit():
    """PIL's global decompression-bomb check off: :func:`read_image_quanta` checks the size itself
    (before decoding) and says how to raise the limit."""
    before = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None
    try:
        yield
    finally:
        Image.MAX_IMAGE_PIXELS = before


def read_image_quanta(
    path: str | os.PathLike, what: str = "image", owner: str | None = None, max_pixels: int | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """An image as 16-bit quanta like GraphicsMagick Q16: RGB int64 (H, W, 3) in 0..65535 (grey
    images repeated in the three channels) and alpha (H, W) (65535 = opaque) or None.

    Images over ``max_pixels`` (default :data:`MAX_PIXELS`) are refused before decoding."""
    path = os.fspath(path)
    by = f" (named by {owner})" if owner else ""
    limit = MAX_PIXELS if max_pixels is None else int(max_pixels)
    if not os.path.isfile(path):
        raise RosMapError(f"{path}: {what}{by} does not exist. Fix the file name or put the image there.")
    try:
        with _own_pixel_limit(), Image.open(path) as im:
            w, h = im.size
            if w * h > limit:
                raise RosMapError(
                    f"{path}: the {what}{by} is {w} x {h} = {w * h} pixels, more than the limit of {limit} "
                    "(a guard against decompression bombs; nothing was decoded). If the map is genuine, raise "
                    f"the limit: load_ros_map(..., max_pixels={w * h}), or max_pixels={w * h} for deep-irl-costmap."
                )
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "PA":
                im = im.convert("RGBA")
            elif mode == "1":
                im = im.convert("L")
            elif mode in ("CMYK", "YCbCr", "LAB", "HSV"):
                im = im.convert("RGB")
            mode = im.mode
            arr = np.asarray(im)
    except OSError as e:
        raise RosMapError(f"{path}: cannot read the {what}{by} ({e}). Save it as an 8-bit PGM or PNG.") from e
    if mode in ("L", "LA", "RGB", "RGBA", "La", "RGBa"):
        q = arr.astype(np.int64) * 257
    elif mode.startswith("I") or mode == "F":
        q = np.clip(np.rint(arr.astype(np.float64)), 0, QUANTUM_MAX).astype(np.int64)
    else:
        raise RosMapError(
            f"{path}: unsupported image mode {mode!r} for the {what}{by}. Save it as PGM or PNG."
        )
    if q.ndim == 2:
        return np.repeat(q[:, :, None], 3, axis=2), None
    if q.shape[2] == 2:  # grey + alpha
        return np.repeat(q[:, :, :1], 3, axis=2), q[:, :, 1]
    if q.shape[2] == 4:
        return q[:, :, :3], q[:, :, 3]
    return q[:, :, :3], None


def occupancy_from_quanta(
    rgb: np.ndarray,
    alpha: np.ndarray | None,
    mode: str,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
) -> np.ndarray:
    """Nav2 ``map_io`` pixel -> occupancy rule on Q16 quanta; int8 (H, W) in {-1, 0..100}."""
    channels = [rgb[:, :, 0], rgb[:, :, 1], rgb[:, :, 2]]
    if mode == "trinary" and alpha is not None:
        channels.append(alpha)
    total = np.sum(np.stack(channels, 0), axis=0)
    # map_io passes sum / n (a double) to scaleQuantumToDouble(Quantum): truncated to an integer quantum.
    mean_q = total // len(channels)
    shade = mean_q.astype(np.float64) / QUANTUM_MAX
    occ = shade if negate else 1.0 - shade
    out = np.full(shade.shape, UNKNOWN, dtype=np.int16)
    if mode == "trinary":
        out[occ < free_thresh] = FREE
        out[occupied_thresh < occ] = OCCUPIED
    elif mode == "scale":
        mid = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
        out = np.where(occupied_thresh < occ, OCCUPIED, np.where(occ < free_thresh, FREE, mid)).astype(
            np.int16
        )
        if alpha is not None:
            out[alpha != QUANTUM_MAX] = UNKNOWN
    elif mode == "raw":
        value = np.floor(shade * 255.0 + 0.5)  # std::round of a non-negative number
        ok = (value >= FREE) & (value <= OCCUPIED)
        out[ok] = value[ok].astype(np.int16)
    else:
        raise ValueError(f"unknown map mode {mode!r}; use one of {MODES}")
    return out.astype(np.int8)


# ---------------------------------------------------------------------- coordinates
def world_to_cell(
    x, y, resolution: float, origin: Sequence[float], shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) in metres -> integer (row, col) arrays (not bounds-checked: use
    :func:`on_map`). ``col = floor((x - ox) / res)``, ``row = H - 1 - floor((y - oy) / res)``."""
    H = int(shape[0])
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    col = np.floor((x - float(origin[0])) / resolution).astype(np.int64)
    row = H - 1 - np.floor((y - float(origin[1])) / resolution).astype(np.int64)
    return row, col


def cell_to_world(
    row, col, resolution: float, origin: Sequence[float], shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) -> world (x, y) in metres of the cell centre (inverse of :func:`world_to_cell`)."""
    H = int(shape[0])
    row = np.asarray(row, dtype=np.float64)
    col = np.asarray(col, dtype=np.float64)
    x = float(origin[0]) + (col + 0.5) * resolution
    y = float(origin[1]) + (H - 1 - row + 0.5) * resolution
    return x, y


def on_map(row, col, shape: tuple[int, int]) -> np.ndarray:
    """bool: (row, col) lies on a map of ``shape``."""
    row, col = np.asarray(row), np.asarray(col)
    return (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])


# ---------------------------------------------------------------------- features
def obstacle_distance(passable: np.ndarray, resolution: float, clip: float | None = None) -> np.ndarray:
    """Euclidean distance in metres from each cell centre to the nearest impassable cell centre
    (0 on impassable cells; the map border is not an obstacle). Clipped at ``clip`` when given;
    without any impassable cell every cell gets ``clip`` (or the map diagonal)."""
    passable = np.asarray(passable, dtype=bool)
    if passable.all():
        far = clip if clip is not None else math.hypot(*passable.shape) * resolution
        return np.full(passable.shape, far, dtype=np.float32)
    d = distance_transform_edt(passable) * resolution
    if clip is not None:
        d = np.minimum(d, clip)
    return d.astype(np.float32)


def read_layer(path: str | os.PathLike, shape: tuple[int, int], name: str, owner: str) -> np.ndarray:
    """An extra raster layer: an image (grey value = mean of R, G, B in [0, 1], alpha ignored; row 0
    = top, like the map) or a float ``.npy`` (H, W) used as is. Must have the map's size."""
    path = os.fspath(path)
    if path.endswith(".npy"):
        if not os.path.isfile(path):
            raise RosMapError(f"{path}: layer {name!r} does not exist. Fix the file name.")
        try:
            arr = np.load(path, allow_pickle=False)
        except Exception as e:
            raise RosMapError(f"{path}: layer {name!r} is not a readable .npy ({e}). Re-create it.") from e
        if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.number):
            raise RosMapError(
                f"{path}: layer {name!r} has shape {arr.shape} / dtype {arr.dtype}; "
                "a layer must be a numeric (H, W) array. Fix it."
            )
        value = arr.astype(np.float64)
    else:
        rgb, _ = read_image_quanta(path, what=f"layer {name!r}", owner=owner)
        value = rgb.sum(2) / (3.0 * QUANTUM_MAX)
    if value.shape != tuple(shape):
        raise RosMapError(
            f"{path}: layer {name!r} is {value.shape[0]} x {value.shape[1]} (rows x cols) but the map "
            f"{owner} is {shape[0]} x {shape[1]}. Resample the layer to the map's size."
        )
    if not np.all(np.isfinite(value)):
        raise RosMapError(f"{path}: layer {name!r} holds NaN/inf values. Replace them with finite numbers.")
    return value.astype(np.float32)


def map_features(
    ros_map: RosMap,
    unknown_passable: bool = False,
    lethal_threshold: int = OCCUPIED,
    distance_clip: float | None = None,
    extra_layers: Mapping[str, str | os.PathLike] | None = None,
    occupancy_channel: bool = False,
) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """Features of a map: ``(features (C, H, W) float32, passable (H, W) bool, names, units)``.

    Channels: ``passable`` (1/0), ``obstacle_distance`` (metres to the nearest impassable cell,
    clipped at ``distance_clip``), ``occupancy`` (value / 100, unknown = 1; only with
    ``occupancy_channel``), then one channel per ``extra_layers`` entry (name -> image or .npy).
    """
    passable = ros_map.passable(unknown_passable, lethal_threshold)
    chans = [passable.astype(np.float32), obstacle_distance(passable, ros_map.resolution, distance_clip)]
    names = ["passable", "obstacle_distance"]
    units = ["1", "m"]
    if occupancy_channel:
        occ = ros_map.occupancy.astype(np.float32) / 100.0
        occ[ros_map.occupancy == UNKNOWN] = 1.0
        chans.append(occ)
        names.append("occupancy")
        units.append("1")
    for name, path in (extra_layers or {}).items():
        if name in names:
            raise RosMapError(
                f"{path}: layer name {name!r} is already used by {names}. Give the layer another name."
            )
        chans.append(read_layer(path, ros_map.shape, name, ros_map.yaml_path))
        names.append(str(name))
        units.append("1" if not os.fspath(path).endswith(".npy") else "?")
    return np.stack(chans, 0), passable, names, units


# ---------------------------------------------------------------------- recorded paths
@dataclass
class RecordedPath:
    """A path read from CSV: ``xy`` (L, 2) metres, optional ``t`` (L,), the CSV ``lines`` (L,)."""

    xy: np.ndarray
    t: np.ndarray | None
    lines: np.ndarray
    source: str


def read_path_csv(path: str | os.PathLike, columns: Sequence[str] | None = None) -> RecordedPath:
    """Read a path of world coordinates from CSV.

    Separators: commas (or, without a comma on the line, whitespace / semicolons). Lines starting
    with ``#`` and blank lines are skipped. With a header (a first row that is not all numbers)
    the columns ``x`` and ``y`` are used, and a time column named one of
    ``t, time, stamp, timestamp, sec, secs`` when present; other columns are ignored. Without a
    header the columns are ``x, y`` or ``x, y, t``; ``columns`` overrides this (e.g.
    ``("t", "x", "y")``). Times, when present, must not decrease.
    """
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise RosMapError(f"{name}: no such path CSV file. Check the path.")
    with open(name, encoding="utf-8", errors="replace") as f:
        raw = f.read().splitlines()
    rows: list[tuple[int, list[str]]] = []
    for i, line in enumerate(raw, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in (s.split(",") if "," in s else s.replace(";", " ").split())]
        rows.append((i, parts))
    if not rows:
        raise RosMapError(f"{name}: the path CSV is empty. Record at least one point as 'x,y' in metres.")

    def is_number(tok: str) -> bool:
        try:
            float(tok)
        except ValueError:
            return False
        return True

    header = None
    if not all(is_number(t) for t in rows[0][1]):
        header = [t.lower() for t in rows[0][1]]
        rows = rows[1:]
        if not rows:
            raise RosMapError(f"{name}: the path CSV has a header but no points. Record at least one point.")
    if columns is not None:
        header = [c.lower() for c in columns]
    if header is None:
        width = len(rows[0][1])
        if width == 2:
            header = ["x", "y"]
        elif width == 3:
            header = ["x", "y", "t"]
        else:
            raise RosMapError(
                f"{name}: line {rows[0][0]} has {width} columns; without a header only 'x,y' or 'x,y,t' "
                "is understood. Add a header naming the x and y columns."
            )
    if "x" not in header or "y" not in header:
        raise RosMapError(
            f"{name}: the header {header} has no 'x' and 'y' columns. Name the metre columns x and y."
        )
    ix, iy = header.index("x"), header.index("y")
    it = next((header.index(c) for c in TIME_COLUMNS if c in header), None)
    xy, ts, lines = [], [], []
    for line_no, parts in rows:
        if len(parts) < len(header):
            raise RosMapError(
                f"{name}: line {line_no} has {len(parts)} columns, the header has {len(header)}. Fix the line."
            )
        try:
            x, y = float(parts[ix]), float(parts[iy])
            t = float(parts[it]) if it is not None else 0.0
        except ValueError as e:
            raise RosMapError(f"{name}: line {line_no}: {e}. Fix the number.") from e
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(t)):
            raise RosMapError(f"{name}: line {line_no} holds a NaN/inf value. Fix or remove the line.")
        xy.append((x, y))
        ts.append(t)
        lines.append(line_no)
    t_arr = np.array(ts) if it is not None else None
    if t_arr is not None and np.any(np.diff(t_arr) < 0):
        k = int(np.argmax(np.diff(t_arr) < 0)) + 1
        raise RosMapError(
            f"{name}: line {lines[k]}: time {t_arr[k]} is earlier than the previous point's "
            f"{t_arr[k - 1]}. Sort the points by time."
        )
    return RecordedPath(np.array(xy, dtype=np.float64), t_arr, np.array(lines, dtype=np.int64), name)


def snap_path(ros_map: RosMap, path: RecordedPath, passable: np.ndarray | None = None) -> np.ndarray:
    """World points -> (L, 2) cells; every point must lie on the map (and on a passable cell when
    ``passable`` is given)."""
    rows, cols = ros_map.world_to_cell(path.xy[:, 0], path.xy[:, 1])
    inside = on_map(rows, cols, ros_map.shape)
    if not inside.all():
        k = int(np.argmin(inside))
        H, W = ros_map.shape
        x0, y0 = ros_map.origin[:2]
        res = ros_map.resolution
        raise RosMapError(
            f"{path.source}: line {path.lines[k]}: point ({path.xy[k, 0]:g}, {path.xy[k, 1]:g}) m lies "
            f"outside the map {ros_map.yaml_path} (x in [{x0:g}, {x0 + W * res:g}), "
            f"y in [{y0:g}, {y0 + H * res:g})). Crop the path or use the map it was recorded on."
        )
    cells = np.stack([rows, cols], 1)
    if passable is not None:
        bad = ~passable[rows, cols]
        if bad.any():
            k = int(np.argmax(bad))
            r, c = cells[k]
            raise RosMapError(
                f"{path.source}: line {path.lines[k]}: point ({path.xy[k, 0]:g}, {path.xy[k, 1]:g}) m falls "
                f"in impassable cell ({r}, {c}) (occupancy {int(ros_map.occupancy[r, c])}) of "
                f"{ros_map.yaml_path}. The path runs through a wall: fix the recording or the map "
                "(unknown cells become passable with unknown_passable=True)."
            )
    return cells


def line_cells(r0: int, c0: int, r1: int, c1: int) -> list[tuple[int, int, bool]]:
    """The cells the segment between the centres of (r0, c0) and (r1, c1) passes through (an
    integer supercover walk), as (row, col, corner): each step is one orthogonal move, or a
    diagonal move (``corner`` True) where the segment passes exactly through a cell corner."""
    dr, dc = r1 - r0, c1 - c0
    nr, nc = abs(dr), abs(dc)
    sr, sc = (dr > 0) - (dr < 0), (dc > 0) - (dc < 0)
    r, c, ir, ic = r0, c0, 0, 0
    out = [(r, c, False)]
    while ir < nr or ic < nc:
        # The next column boundary is crossed at t = (ic + 1/2) / nc, the next row one at (ir + 1/2) / nr.
        decision = (1 + 2 * ic) * nr - (1 + 2 * ir) * nc
        if decision == 0:
            r, c, ir, ic = r + sr, c + sc, ir + 1, ic + 1
            out.append((r, c, True))
        elif decision < 0:
            c, ic = c + sc, ic + 1
            out.append((r, c, False))
        else:
            r, ir = r + sr, ir + 1
            out.append((r, c, False))
    return out


def densify_cells(
    cells: np.ndarray,
    passable: np.ndarray,
    connectivity: int = 8,
    where: str = "path",
    lines: Sequence[int] | None = None,
) -> np.ndarray:
    """Consecutive cells -> a path of single valid moves (GridMDP rules).

    Each gap is filled with the cells the straight segment between the two cell centres passes
    through (:func:`line_cells`); every one must be passable, otherwise :class:`RosMapError`
    (the path goes through a wall). Where the segment passes exactly through a corner, the
    diagonal is kept if both orthogonal neighbours are passable, else it goes through the one that
    is (neither: error). With 8-connectivity, two orthogonal steps that turn a corner are then merged
    into one diagonal move when the other corner cell is passable too (no corner cutting) and the
    turning cell is not a recorded one (every recorded cell stays on the path). Consecutive
    duplicates are dropped.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    passable = np.asarray(passable, dtype=bool)
    if len(cells) == 0:
        raise RosMapError(f"{where}: no points. Record at least one point.")

    def fail_at(k: int, msg: str) -> None:
        line = f"line {lines[k]}" if lines is not None else f"point {k}"
        line0 = f"line {lines[k - 1]}" if lines is not None else f"point {k - 1}"
        raise RosMapError(
            f"{where}: the segment from {line0} (cell {tuple(int(v) for v in cells[k - 1])}) to {line} "
            f"(cell {tuple(int(v) for v in cells[k])}) {msg}. The path runs through a wall: fix the "
            "recording (or the map; unknown cells become passable with unknown_passable=True)."
        )

    for k, (r, c) in enumerate(cells):
        if not passable[r, c]:
            line = f"line {lines[k]}" if lines is not None else f"point {k}"
            raise RosMapError(
                f"{where}: {line}: cell ({r}, {c}) is impassable. The path runs through a wall: fix the "
                "recording or the map."
            )
    out: list[tuple[int, int]] = [(int(cells[0, 0]), int(cells[0, 1]))]
    anchors = [True]  # the recorded cells: kept by the diagonal merge
    for k in range(1, len(cells)):
        (r0, c0), (r1, c1) = out[-1], (int(cells[k, 0]), int(cells[k, 1]))
        if (r0, c0) == (r1, c1):
            continue
        walk = line_cells(r0, c0, r1, c1)
        for j in range(1, len(walk)):
            r, c, corner = walk[j]
            pr, pc = walk[j - 1][:2]
            if not passable[r, c]:
                fail_at(k, f"crosses impassable cell ({r}, {c})")
            if corner:
                a, b = passable[pr, c], passable[r, pc]  # the two orthogonal neighbours
                if connectivity == 8 and corner_free(passable, pr, pc, r - pr, c - pc):
                    pass
                elif a:
                    out.append((pr, c))
                    anchors.append(False)
                elif b:
                    out.append((r, pc))
                    anchors.append(False)
                else:
                    fail_at(k, f"squeezes diagonally between impassable cells ({pr}, {c}) and ({r}, {pc})")
            out.append((r, c))
            anchors.append(j == len(walk) - 1)
    path = np.array(out, dtype=np.int64)
    if connectivity == 8:
        path = _merge_diagonals(path, passable, anchors)
    return path


def _merge_diagonals(path: np.ndarray, passable: np.ndarray, anchors: Sequence[bool]) -> np.ndarray:
    """Replace orthogonal corner turns a -> b -> c by the diagonal a -> c where the other corner is
    passable and b is not a recorded cell (greedy, left to right)."""
    out = [tuple(path[0])]
    k = 1
    while k < len(path):
        a, b = out[-1], tuple(path[k])
        if k + 1 < len(path) and not anchors[k]:
            c = tuple(path[k + 1])
            d1 = (b[0] - a[0], b[1] - a[1])
            d2 = (c[0] - b[0], c[1] - b[1])
            unit = abs(d1[0]) + abs(d1[1]) == 1 and abs(d2[0]) + abs(d2[1]) == 1
            perpendicular = unit and d1[0] * d2[0] + d1[1] * d2[1] == 0
            # b is passable (on the path); the diagonal a -> c must not cut the other corner.
            if perpendicular and corner_free(passable, a[0], a[1], c[0] - a[0], c[1] - a[1]):
                out.append(c)
                k += 2
                continue
        out.append(b)
        k += 1
    return np.array(out, dtype=np.int64)


def path_to_cells(
    ros_map: RosMap,
    csv_path: str | os.PathLike,
    passable: np.ndarray | None = None,
    connectivity: int = 8,
    columns: Sequence[str] | None = None,
) -> np.ndarray:
    """Read, snap and densify one CSV path: (L, 2) (row, col) cells in valid single moves."""
    if passable is None:
        passable = ros_map.passable()
    rec = read_path_csv(csv_path, columns)
    cells = snap_path(ros_map, rec, passable)
    return densify_cells(cells, passable, connectivity, where=rec.source, lines=rec.lines)


def ros_map_dataset(
    ros_map: RosMap | str | os.PathLike,
    csv_paths: Sequence[str | os.PathLike],
    goal: str | None = "last",
    unknown_passable: bool = False,
    lethal_threshold: int = OCCUPIED,
    distance_clip: float | None = None,
    extra_layers: Mapping[str, str | os.PathLike] | None = None,
    occupancy_channel: bool = False,
    connectivity: int = 8,
    columns: Sequence[str] | None = None,
) -> GridDataset:
    """A validated :class:`GridDataset` from a ROS map and recorded CSV paths.

    ``goal``: ``"last"`` makes each path's last cell its goal; since goals are per map in a
    GridDataset, each path then gets its own map entry (the arrays are shared in memory, and
    ``meta["map_entries"] = "one per path"``). ``"shared"``: one map whose goal mask is the set of
    all last cells (a path may not pass through another path's goal). ``None``: one map, no goals.
    The other arguments are those of :func:`map_features` and :func:`read_path_csv`.
    """
    if goal not in GOAL_MODES:
        raise ValueError(f"goal must be one of {GOAL_MODES}, got {goal!r}")
    if not isinstance(ros_map, RosMap):
        ros_map = load_ros_map(ros_map)
    if len(csv_paths) == 0:
        raise RosMapError(f"{ros_map.yaml_path}: no path CSV files given. Pass at least one recorded path.")
    features, passable, names, units = map_features(
        ros_map, unknown_passable, lethal_threshold, distance_clip, extra_layers, occupancy_channel
    )
    trajs = [path_to_cells(ros_map, p, passable, connectivity, columns) for p in csv_paths]
    sources = [os.fspath(p) for p in csv_paths]
    for src, cells in zip(sources, trajs, strict=True):
        last = tuple(int(v) for v in cells[-1])
        seen = [k for k in range(len(cells) - 1) if tuple(cells[k]) == last]
        if goal is not None and seen:
            raise RosMapError(
                f"{src}: the path visits its last cell {last} already at step {seen[0]}; as the goal it may "
                "only be reached at the end. Trim the recording or build the dataset with goal=None."
            )
    goals = None
    if goal == "last":
        n_maps = len(trajs)
        traj_map = np.arange(n_maps)
        goals = []
        for cells in trajs:
            g = np.zeros_like(passable)
            g[cells[-1, 0], cells[-1, 1]] = True
            goals.append(g)
    else:
        n_maps = 1
        traj_map = np.zeros(len(trajs), dtype=np.int64)
        if goal == "shared":
            g = np.zeros_like(passable)
            for cells in trajs:
                g[cells[-1, 0], cells[-1, 1]] = True
            for src, cells in zip(sources, trajs, strict=True):
                hit = [k for k in range(len(cells) - 1) if g[cells[k, 0], cells[k, 1]]]
                if hit:
                    raise RosMapError(
                        f"{src}: step {hit[0]} passes through cell {tuple(int(v) for v in cells[hit[0]])}, the goal of another "
                        "path. With goal='shared' no path may cross another's goal: use goal='last'."
                    )
            goals = [g]
    meta = {
        "source": "ros_map",
        "map_yaml": ros_map.yaml_path,
        "map_image": ros_map.image_path,
        "mode": ros_map.mode,
        "negate": ros_map.negate,
        "occupied_thresh": ros_map.occupied_thresh,
        "free_thresh": ros_map.free_thresh,
        "origin_yaw": ros_map.origin[2],
        "unknown_passable": unknown_passable,
        "lethal_threshold": lethal_threshold,
        "distance_clip": distance_clip,
        "occupancy_channel": occupancy_channel,
        "extra_layers": {k: os.fspath(v) for k, v in (extra_layers or {}).items()},
        "paths": sources,
        "goal": goal,
        "map_entries": "one per path" if goal == "last" else "one",
    }
    return GridDataset(
        features=[features] * n_maps,
        passable=[passable] * n_maps,
        feature_names=names,
        trajectories=trajs,
        traj_map=traj_map,
        goals=goals,
        cell_size=np.full(n_maps, ros_map.resolution),
        origin=np.tile(ros_map.origin_xy, (n_maps, 1)),
        connectivity=connectivity,
        feature_units=units,
        meta=meta,
        source=ros_map.yaml_path,
    )
