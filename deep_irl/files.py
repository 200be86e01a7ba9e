"""Atomic file writes, the one way deep-irl writes a file that must never be half there.

``with atomic_write(path) as tmp:`` gives a temporary name in the same folder; when the block
ends without an error the file is flushed to disk (fsync), given the permissions a plain
``open()`` would give (0666 minus the umask, so a group can read checkpoints when the umask
says so; ``mkstemp`` alone makes them owner-only) and renamed over ``path`` in one step, and
the folder entry is synced too. On an error, or a kill, ``path`` keeps its old content.
A killed write can leave ``.<name>.*.tmp`` behind; :func:`remove_stale_temporaries` clears them.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

TMP_SUFFIX = ".tmp"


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
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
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
