"""ROS map_server maps: the YAML and its image as occupancy values, and the cell <-> world rule.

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

Features computed from a map are :mod:`deep_irl.io.map_features`; recorded paths snapped to its
cells and the dataset built from both are :mod:`deep_irl.io.recorded_paths`. Every problem raises
:class:`RosMapError` with the file, the item and the fix. docs/nav2.md has the details.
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

from deep_irl.data.archive import DatasetError

MODES = ("trinary", "scale", "raw")
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
OCCUPIED = 100
FREE = 0
UNKNOWN = -1
QUANTUM_MAX = 65535  # GraphicsMagick Q16, as Nav2 is built on Ubuntu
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

    def provenance(self) -> dict:
        """What a dataset built on this map records of it (``meta``)."""
        return {
            "source": "ros_map",
            "map_yaml": self.yaml_path,
            "map_image": self.image_path,
            "mode": self.mode,
            "negate": self.negate,
            "occupied_thresh": self.occupied_thresh,
            "free_thresh": self.free_thresh,
            "origin_yaw": self.origin[2],
        }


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
    except RosMapError:
        raise
    except (OSError, ValueError, SyntaxError, EOFError) as e:  # PIL's decoders raise all of these
        # (a text file named .pgm whose header is not numbers: ValueError from the PPM plugin)
        raise RosMapError(
            f"{path}: cannot read the {what}{by} ({type(e).__name__}: {e}). Save it as an 8-bit PGM or PNG."
        ) from e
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
