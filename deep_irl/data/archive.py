"""Reading a dataset ``.npz`` member by member, each checked before it is used.

``np.load`` trusts what a file declares: a header may claim terabytes (allocated before a byte is
read), a float array passed where indices belong is silently truncated by ``astype(int)``, a
damaged member surfaces as a bare ``zlib.error``. :class:`Archive` reads each array's ``.npy``
header first and checks its dtype kind, number of dimensions and size (against a limit and
against the bytes the member really holds) before reading its data, never unpickles, and turns
every failure into a :class:`DatasetError` naming the file, the array and
the fix.
"""

from __future__ import annotations

import difflib
import json
import os
import zipfile
import zlib
from dataclasses import dataclass

import numpy as np

FORMAT_VERSION = 1
MAX_ARRAY_BYTES = 4 << 30  # 4 GiB per array unless the caller allows more
KIND_NAMES = {"b": "bool", "i": "integer", "u": "integer", "f": "float", "U": "string", "S": "string"}


class DatasetError(ValueError):
    """A dataset file or object is invalid; the message names the file, the item and the fix.

    ``settings``: the arguments the message names (e.g. ``("horizon",)``), so that the app layer
    can say which config keys set them."""

    def __init__(self, message: str, settings: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.settings = tuple(settings)


def _size(n: int) -> str:
    if n < 1 << 20:
        return f"{n} bytes"
    if n < 1 << 30:
        return f"{n / 2**20:.3g} MiB"
    return f"{n / 2**30:.3g} GiB"


def kinds_text(kinds: str) -> str:
    names = []
    for k in kinds:
        if KIND_NAMES[k] not in names:
            names.append(KIND_NAMES[k])
    return " or ".join(names)


class Archive:
    """An opened ``.npz``; ``arr = Archive(path).array("traj_map", "iu", ndim=1)``."""

    def __init__(self, path: str | os.PathLike, max_bytes: int | None = None) -> None:
        self.path = os.fspath(path)
        self.max_bytes = MAX_ARRAY_BYTES if max_bytes is None else int(max_bytes)
        if not os.path.exists(self.path):
            raise DatasetError(
                f"{self.path}: no such file. Check the path, or build a dataset from your map and recordings "
                "with deep-irl-data (docs/nav2.md)."
            )
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError, ValueError) as e:
            raise DatasetError(
                f"{self.path}: not a readable .npz dataset ({e}): the file is damaged, truncated or not "
                "an .npz. Re-create the file (GridDataset.save / TTCLatticeDataset.save)."
            ) from e
        self.members = {
            info.filename[: -len(".npy")]: info
            for info in self.zip.infolist()
            if info.filename.endswith(".npy")
        }

    def close(self) -> None:
        self.zip.close()

    def __enter__(self) -> Archive:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __contains__(self, key: str) -> bool:
        return key in self.members

    @property
    def keys(self) -> list[str]:
        return list(self.members)

    def fail(self, what: str, fix: str, settings: tuple[str, ...] = ()) -> None:
        raise DatasetError(f"{self.path}: {what}. {fix}", settings)

    def header(self, key: str) -> tuple[tuple[int, ...], np.dtype, bool]:
        """(shape, dtype, fortran_order) from the member's .npy header, without reading its data."""
        self.require(key)
        try:
            with self.zip.open(self.members[key]) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
        except (ValueError, EOFError, OSError, zipfile.BadZipFile, zlib.error) as e:
            self.fail(
                f"array {key!r} is damaged: its .npy header cannot be read ({e})", "Re-create the file."
            )
        return tuple(int(n) for n in shape), np.dtype(dtype), bool(fortran)

    def require(self, key: str, why: str = "") -> None:
        if key not in self.members:
            self.fail(
                f"the array {key!r} is missing{why}",
                "Re-create the file with deep-irl (GridDataset.save / TTCLatticeDataset.save).",
            )

    def array(
        self, key: str, kinds: str, ndim: int | None = None, fix: str = "Re-create the file."
    ) -> np.ndarray:
        """The array ``key``, after checking its dtype kind (e.g. ``"iu"``: integers), its number of
        dimensions and its declared size."""
        shape, dtype, _ = self.header(key)
        if dtype.hasobject:
            self.fail(
                f"array {key!r} holds Python objects (dtype {dtype}); deep-irl never unpickles data",
                "Store plain numeric or string arrays.",
            )
        if dtype.kind not in kinds:
            self.fail(
                f"array {key!r} has dtype {dtype} ({KIND_NAMES.get(dtype.kind, dtype.kind)}), expected "
                f"{kinds_text(kinds)}",
                fix,
            )
        if ndim is not None and len(shape) != ndim:
            self.fail(f"array {key!r} has shape {shape}, expected {ndim} dimensions", fix)
        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if nbytes > self.max_bytes:
            self.fail(
                f"array {key!r} declares shape {shape} ({_size(nbytes)}), more than the limit of "
                f"{_size(self.max_bytes)} (nothing was read)",
                "If the file is genuine, raise the limit: load_dataset(path, max_array_bytes=...) "
                "(read_dataset: max_array_gb=...).",
                ("max_array_gb",),
            )
        stored = self.members[key].file_size
        if nbytes > stored:
            self.fail(
                f"array {key!r} declares shape {shape} ({nbytes} bytes) but its member holds {stored} bytes",
                "The file is damaged; re-create it.",
            )
        try:
            with self.zip.open(self.members[key]) as f:
                return np.lib.format.read_array(f, allow_pickle=False)
        except (ValueError, EOFError, OSError, zipfile.BadZipFile, zlib.error) as e:
            self.fail(f"array {key!r} is damaged ({type(e).__name__}: {e})", "Re-create the file.")

    def scalar(self, key: str, kinds: str):
        """A 0-d array ``key`` as a Python value."""
        a = self.array(key, kinds)
        if a.shape != ():
            self.fail(f"{key!r} has shape {a.shape}, expected a single value", "Re-create the file.")
        return a.item()

    def strings(self, key: str, n: int | None = None) -> list[str]:
        a = self.array(key, "US", ndim=1)
        if n is not None and len(a) != n:
            self.fail(f"{key!r} holds {len(a)} names, expected {n}", "Give one name per channel.")
        return [s.decode() if isinstance(s, bytes) else str(s) for s in a.tolist()]

    def json(self, key: str) -> dict:
        text = self.scalar(key, "US")
        text = text.decode() if isinstance(text, bytes) else text
        if not text:
            return {}
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            self.fail(f"{key!r} is not JSON ({e})", "Store the metadata with json.dumps of a dict.")
        if not isinstance(doc, dict):
            self.fail(f"{key!r} holds a JSON {type(doc).__name__}, expected an object", "Store a dict.")
        return doc

    def offsets(self, key: str, rows_key: str, n: int, rows: int) -> np.ndarray:
        """``key`` as offsets of ``n`` sequences into ``rows`` rows of ``rows_key``: starting at 0,
        non-decreasing, ending at ``rows`` (every row belongs to exactly one sequence)."""
        off = self.array(key, "iu", ndim=1)
        if len(off) != n + 1:
            self.fail(
                f"{key!r} has {len(off)} entries for {n} sequences, expected {n + 1}", "Re-create the file."
            )
        if off[0] != 0 or np.any(np.diff(off.astype(np.int64)) < 0):
            self.fail(
                f"{key!r} must start at 0 and never decrease, got {off[:8].tolist()}...",
                "Re-create the file.",
            )
        if int(off[-1]) != rows:
            self.fail(
                f"{key!r} ends at {int(off[-1])} but {rows_key!r} has {rows} rows: "
                + (
                    f"rows {int(off[-1])}..{rows - 1} belong to no sequence"
                    if int(off[-1]) < rows
                    else "the offsets point past its end"
                ),
                "Every row must belong to one sequence; re-create the file.",
            )
        return off.astype(np.int64)

    # ------------------------------------------------------------------ what every dataset kind reads
    def check_header(self, kind: str, known: set[str], extra_prefix: str | None = None) -> None:
        """The format version, the kind, and no array the kind does not know (a misspelt optional
        array would otherwise be dropped without a word)."""
        if "format_version" not in self:
            self.fail(
                "no format_version array; this is not a deep-irl dataset", "Create it with GridDataset.save."
            )
        version = self.scalar("format_version", "iu")
        if version != FORMAT_VERSION:
            self.fail(
                f"unknown format version {version}; this deep-irl reads version {FORMAT_VERSION}",
                "Upgrade deep-irl or re-create the file.",
            )
        got = self.scalar("kind", "US") if "kind" in self else "?"
        if got != kind:
            self.fail(f"this is a {got!r} dataset, not {kind!r}", "Use load_dataset().")
        unknown = [
            k for k in self.keys if k not in known and not (extra_prefix and k.startswith(extra_prefix))
        ]
        if unknown:
            hints = [
                f"{k!r} (did you mean {difflib.get_close_matches(k, known, 1)[0]!r}?)"
                if difflib.get_close_matches(k, known, 1)
                else repr(k)
                for k in unknown
            ]
            self.fail(
                f"unknown arrays {', '.join(hints)} in a {kind} dataset",
                f"Use the keys of docs/data.md: {sorted(known)}.",
            )

    def shaped(self, key: str, kinds: str, shape: tuple[int, ...], like: str = "") -> np.ndarray:
        """Array ``key`` of dtype kind ``kinds`` and exactly ``shape`` (``like``: whose shape it
        must match, for the message)."""
        arr = self.array(key, kinds, ndim=len(shape))
        if arr.shape != shape:
            self.fail(f"{key!r} has shape {arr.shape}, expected {shape}{like}", "Re-create the file.")
        return arr

    def optional(self, key: str, kinds: str, shape: tuple[int, ...]) -> np.ndarray | None:
        """:meth:`shaped` when the file holds ``key``, else None."""
        return self.shaped(key, kinds, shape) if key in self else None

    def sequences(self, offsets_key: str, rows_key: str, n: int, rows: np.ndarray) -> list[np.ndarray]:
        """``n`` variable-length sequences: ``rows`` cut at the offsets ``offsets_key``."""
        off = self.offsets(offsets_key, rows_key, n, len(rows))
        return [rows[off[j] : off[j + 1]] for j in range(n)]

    def actions(self, n: int) -> list[np.ndarray] | None:
        """The optional actions of ``n`` demonstrations: ``actions`` and ``action_offsets`` come
        together."""
        if "actions" not in self and "action_offsets" not in self:
            return None
        for key, other in (("actions", "action_offsets"), ("action_offsets", "actions")):
            self.require(key, f" (the file has {other!r}, and one needs the other)")
        acts = self.array("actions", "iu", ndim=1, fix="Store action indices as integers (-1: not recorded).")
        return self.sequences("action_offsets", "actions", n, acts)

    def map_stack(self) -> MapStack:
        """``feature_names``, ``map_shape`` and ``features`` of a grid-map file, with their shapes
        checked against each other (before the features are read where the header tells)."""
        names = self.strings("feature_names")
        C = len(names)
        shapes = self.array("map_shape", "iu", ndim=2, fix="Give (H, W) of each map as integers.")
        n = len(shapes)
        if shapes.shape[1:] != (2,):
            self.fail(f"map_shape has shape {shapes.shape}, expected (N, 2)", "Give (H, W) of each map.")
        feats = self.array("features", "f", ndim=4, fix="Store features as float32 (N, C, H, W).")
        if feats.shape[:2] != (n, C):
            self.fail(
                f"features have shape {feats.shape}, expected ({n}, {C}, H, W) for {n} maps of {C} "
                f"channels {names}",
                "Store one (C, H, W) block per map, channels in feature_names order.",
            )
        H, W = feats.shape[2:]
        bad = np.flatnonzero(
            (shapes[:, 0] < 1) | (shapes[:, 0] > H) | (shapes[:, 1] < 1) | (shapes[:, 1] > W)
        )
        if bad.size:
            i = int(bad[0])
            self.fail(
                f"map_shape[{i}] = {tuple(int(x) for x in shapes[i])} is outside 1..{H} x 1..{W} "
                "(the padded arrays' size)",
                "Give each map's true (H, W); negative or oversized shapes would crop or misread it.",
            )
        return MapStack(self, names, shapes, feats)


@dataclass
class MapStack:
    """The per-map arrays of a grid-map file (grid and pose-lattice datasets): ``names`` (C,),
    ``shapes`` (N, 2) each map's true (H, W), ``features`` (N, C, H, W) padded."""

    archive: Archive
    names: list[str]
    shapes: np.ndarray
    features: np.ndarray

    @property
    def n(self) -> int:
        return len(self.shapes)

    @property
    def padded_shape(self) -> tuple[int, int]:
        return tuple(self.features.shape[2:])

    def grid(self, key: str, kinds: str, *, optional: bool = False) -> np.ndarray | None:
        """Per-cell array ``key`` (N, H, W) of the padded size (None when ``optional`` and absent)."""
        if optional and key not in self.archive:
            return None
        return self.archive.shaped(key, kinds, (self.n, *self.padded_shape), " like features' (N, H, W)")

    def fields(self) -> dict:
        """The constructor arguments every grid-map kind shares: features and passable masks
        (cropped to each map), feature names and units, cell sizes, origins, map groups, meta and
        the file's name as ``source``."""
        a, n = self.archive, self.n
        return {
            "features": self.per_map(self.features),
            "passable": self.per_map(self.grid("passable", "b")),
            "feature_names": self.names,
            "feature_units": a.strings("feature_units", len(self.names)) if "feature_units" in a else None,
            "cell_size": a.optional("cell_size", "fiu", (n,)),
            "origin": a.optional("origin", "fiu", (n, 2)),
            "map_group": a.optional("map_group", "iu", (n,)),
            "meta": a.json("meta_json") if "meta_json" in a else {},
            "source": a.path,
        }

    def per_map(self, arr: np.ndarray | None) -> list[np.ndarray] | None:
        """A padded (N, ..., H, W) array as N arrays cropped to each map's size."""
        if arr is None:
            return None
        return [arr[i][..., : self.shapes[i][0], : self.shapes[i][1]] for i in range(self.n)]
