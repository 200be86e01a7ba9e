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

import json
import os
import zipfile
import zlib

import numpy as np

MAX_ARRAY_BYTES = 4 << 30  # 4 GiB per array unless the caller allows more
KIND_NAMES = {"b": "bool", "i": "integer", "u": "integer", "f": "float", "U": "string", "S": "string"}


class DatasetError(ValueError):
    """A dataset file or object is invalid; the message names the file, the item and the fix."""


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
                f"{self.path}: no such file. Create it with a scripts/make_*.py script or check the path."
            )
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError, ValueError) as e:
            raise DatasetError(
                f"{self.path}: not a readable .npz dataset ({e}): the file is damaged, truncated or not "
                "an .npz. Re-create the file (GridDataset.save / LatticeDataset.save)."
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

    def fail(self, what: str, fix: str) -> None:
        raise DatasetError(f"{self.path}: {what}. {fix}")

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
                "Re-create the file with deep-irl (GridDataset.save / LatticeDataset.save).",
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
                "If the file is genuine, raise the limit: load_dataset(path, max_array_bytes=...) or "
                "data.max_array_gb=... on the command line.",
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
