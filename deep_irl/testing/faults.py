"""Helpers for the fault tests (tests/reliability/): tiny datasets, damaged files, file hashes.

Each damage is made the way it happens (a byte flipped in a compressed member, a header that
declares more than it holds, a file cut short), so that the tests exercise the real failure and
not a stand-in.
"""

from __future__ import annotations

import hashlib
import io
import sys
import zipfile
from pathlib import Path

import numpy as np

from deep_irl.data import GridDataset, TTCLatticeDataset

# A training run as small as the app allows: the debug preset without images, training-set
# metrics or TensorBoard (seconds).
TINY_RUN = (
    "debug=fast",
    "logger.enabled=false",
    "trainer.image_every=0",
    "trainer.eval_train=false",
    "trainer.threads=1",
)


def train_command(*overrides: str) -> list[str]:
    """``deep-irl-train OVERRIDES`` as a subprocess command line (exit codes are part of the contract)."""
    return [sys.executable, "-m", "deep_irl.app.train", *overrides]


def tiny_grid(**changes) -> GridDataset:
    """Two 5 x 6 maps with a wall, a goal each and three demonstrations that end at their goal."""
    rng = np.random.default_rng(0)
    passable = np.ones((5, 6), dtype=bool)
    passable[1:4, 3] = False  # a wall with a gap at the top and the bottom
    goals = [np.zeros((5, 6), dtype=bool), np.zeros((5, 6), dtype=bool)]
    goals[0][2, 5] = True
    goals[1][4, 0] = True
    args = dict(
        features=[rng.random((3, 5, 6)).astype(np.float32) for _ in range(2)],
        passable=[passable, passable.copy()],
        feature_names=["road", "grass", "dist"],
        trajectories=[
            np.array([[2, 0], [1, 1], [0, 2], [0, 3], [0, 4], [1, 5], [2, 5]]),
            np.array([[4, 1], [4, 2], [4, 3], [4, 4], [3, 5], [2, 5]]),
            np.array([[0, 5], [1, 4], [2, 4], [3, 4], [4, 4], [4, 3], [4, 2], [4, 1], [4, 0]]),
        ],
        traj_map=[0, 0, 1],
        goals=goals,
        meta={"generator": "deep_irl.testing.faults"},
    )
    args.update(changes)
    return GridDataset(**args)


def tiny_lattice(**changes) -> TTCLatticeDataset:
    """Two 3-node lattices (node 2 terminal) with one decision each."""
    args = dict(
        node_features=np.random.default_rng(0).random((2, 3, 2)).astype(np.float32),
        next_state=np.array([[[1, 2], [2, 2], [2, 2]]] * 2),
        available=np.ones((2, 3, 2), dtype=bool),
        terminal=np.array([[False, False, True]] * 2),
        feature_names=["risk", "speed"],
        trajectories=[np.array([0, 2]), np.array([0, 1])],
        traj_map=[0, 1],
        actions=[np.array([1]), np.array([0])],
        true_reward=np.zeros((2, 3), dtype=np.float32),
    )
    args.update(changes)
    return TTCLatticeDataset(**args)


def file_hashes(folder: str | Path) -> dict[str, str]:
    """sha256 of every file below ``folder`` (relative path -> digest); what "nothing lost" compares."""
    root = Path(folder)
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def read_arrays(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def write_arrays(path: str | Path, arrays: dict, compressed: bool = True) -> None:
    """An .npz of ``arrays`` exactly as given (no checks: the point is to write bad files)."""
    (np.savez_compressed if compressed else np.savez)(path, **arrays)


def flip_member_byte(path: str | Path, key: str) -> None:
    """Damage the compressed data of member ``key`` (one byte in the middle), leaving the zip
    directory intact: reading the member fails with zlib's error or a CRC mismatch."""
    raw = bytearray(Path(path).read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(f"{key}.npy")
    # local header: 30 bytes + name + extra, then the compressed data
    name_len = int.from_bytes(raw[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28 : info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    raw[start + info.compress_size // 2] ^= 0xFF
    Path(path).write_bytes(bytes(raw))


def declare_shape(path: str | Path, key: str, shape: tuple[int, ...], dtype: str = "<f4") -> None:
    """Replace member ``key`` by a .npy header that declares ``shape`` and holds no data (what a
    damaged or hostile file looks like to ``np.load``: it would allocate the declared size)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": dtype, "fortran_order": False, "shape": tuple(int(s) for s in shape)}
    )
    members = {}
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            members[info.filename] = z.read(info)
    members[f"{key}.npy"] = header.getvalue()  # the magic string and the header, no data
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)


def truncate_file(path: str | Path, keep: float = 0.5) -> None:
    """Cut the file to ``keep`` of its bytes (a copy or download that stopped)."""
    raw = Path(path).read_bytes()
    Path(path).write_bytes(raw[: int(len(raw) * keep)])
