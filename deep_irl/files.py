"""Atomic file writes, the one way deep-irl writes a file that must never be half there.

``with atomic_write(path) as tmp:`` gives a temporary name in the same folder; when the block
ends without an error the file is flushed to disk (fsync), given the permissions a plain
``open()`` would give (0666 minus the umask, so a group can read checkpoints when the umask
says so; ``mkstemp`` alone makes them owner-only) and renamed over ``path`` in one step, and
the folder entry is synced too. On an error, or a kill, ``path`` keeps its old content.
A killed write can leave ``.<name>.*.tmp`` behind; :func:`remove_stale_temporaries` clears them.
A write that finds no room (disk full, quota, the file-size limit) raises :class:`DiskFullError`
naming the file, whichever library did the writing (safetensors reports it in its own type).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

TMP_SUFFIX = ".tmp"

#: errno values of a write that found no room
NO_ROOM = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


class DiskFullError(OSError):
    """A file could not be written for lack of room; the message names the file. ``errno`` is
    the system's (ENOSPC, EFBIG for the file-size limit, EDQUOT)."""

    def __init__(self, path: str, code: int, detail: str) -> None:
        super().__init__(
            f"cannot write {path}: disk full ({detail}, os error {code}: the disk, its quota or the "
            "file-size limit (ulimit -f) leaves no room for it). Free space or write elsewhere, and "
            "run again; the file keeps its previous content, if it had one."
        )
        self.errno = code


def _no_room(e: BaseException) -> int | None:
    """The errno of a write that found no room, also from a library that wraps it in its own
    error type (safetensors: ``I/O error: File too large (os error 27)``), else None."""
    if isinstance(e, OSError):
        return e.errno if e.errno in NO_ROOM else None
    m = re.search(r"os error (\d+)", str(e))
    return int(m.group(1)) if m and int(m.group(1)) in NO_ROOM else None


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[str]:
    """Write to the yielded temporary path; it replaces ``path`` atomically when the block succeeds."""
    path = os.path.abspath(os.fspath(path))
    folder, name = os.path.split(path)
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=TMP_SUFFIX)
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        code = None if isinstance(e, DiskFullError) else _no_room(e)
        if code is not None:
            raise DiskFullError(path, code, os.strerror(code)) from e
        raise
    with contextlib.suppress(OSError):  # make the rename itself durable (not on every filesystem)
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def remove_stale_temporaries(folder: str | os.PathLike, name: str) -> list[Path]:
    """Delete the temporaries a killed :func:`atomic_write` of ``folder/name`` left; returns them."""
    gone = []
    for p in Path(folder).glob(f".{name}.*{TMP_SUFFIX}"):
        with contextlib.suppress(OSError):
            p.unlink()
            gone.append(p)
    return gone
