"""The run directory's rules: one process at a time, nothing of a previous run lost by accident,
resume only into the same experiment.

* :class:`RunLock`: ``<run dir>/run.lock`` (pid, host, process start time) keeps a second process
  out while a run is in progress; a lock left by a killed run (its pid is gone on this host, or
  now belongs to another process, or it was an earlier incarnation of this Slurm job: same
  ``SLURM_JOB_ID``, as after a requeue) is detected and taken over. Any other lock from another
  host cannot be checked and is refused with the way out (delete the file when that job is gone).
* :func:`prepare`: with the lock held, clears stray temporaries of killed writes, then decides
  fresh start or resume from ``trainer.resume`` (``true`` | ``false`` | ``auto``) and
  ``overwrite``: a directory that holds a run (a checkpoint or ``metrics.json``) is refused
  without one of them, ``trainer.resume=true`` without a checkpoint is an error, and a resumed
  config may differ from the checkpoint's only in :data:`RESUME_MAY_CHANGE`.

docs/reliability.md states the rules; tests/reliability/ checks them.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from deep_irl.app.config import ConfigError
from deep_irl.files import remove_stale_temporaries
from deep_irl.training.checkpoint import read_metadata

log = logging.getLogger("deep_irl.train")

LOCK_NAME = "run.lock"
CHECKPOINTS = ("last.safetensors", "best.safetensors")
# What one deep-irl-train run writes into its directory (overwrite=true removes these).
RUN_OUTPUTS = ("checkpoints", "metrics.json", "tb", "config.yaml")
# Written later from a run by other commands: stale after an overwrite (left, with a warning).
DERIVED_OUTPUTS = ("export", "costmaps")

# Keys a resumed run may change (a key, or a prefix ending in "."): how long, how often to log,
# evaluate and checkpoint, where to run, and the learning rate (applied to the restored
# optimiser). Everything else (data, split, seed, model, planner, objective, other optimiser
# settings) defines the experiment and must match the checkpoint's config.
RESUME_MAY_CHANGE = (
    "trainer.steps",
    "trainer.resume",
    "trainer.log_every",
    "trainer.eval_every",
    "trainer.eval_paths",
    "trainer.eval_train",
    "trainer.eval_batch_maps",
    "trainer.image_every",
    "trainer.image_maps",
    "trainer.checkpoint_every",
    "trainer.success_tolerance",
    "trainer.select",
    "trainer.early_stop_patience",
    "trainer.track_visitation",
    "trainer.diverge_factor",
    "trainer.diverge_patience",
    "trainer.threads",
    "trainer.device",
    "data.max_array_gb",
    "planner.memory_gb",  # how much the planner keeps, not what it plans (the same plan to rounding)
    "planner._target_",  # recorded since the planner group builds a PlannerSpec
    "optim.lr",
    "logger.",
    "paths.",
    "overwrite",
    "optimized_metric",
    "task_name",
    "experiment_name",
)


# Keys added to the config after a checkpoint may have been written: such a checkpoint ran as
# with these values (a demonstration cut short was kept as given).
DEFAULTS_OF_NEWER_KEYS = {
    "data.incomplete": "truncate",
    "overwrite": False,
    "data.windows": None,  # whole maps (before windows existed)
    "data.speed_labels": None,  # not checked (before data.speed_labels existed)
}


class RunDirError(ConfigError):
    """The run directory cannot be used as asked; the message names it and the way out."""


# ---------------------------------------------------------------------- the lock
def _process_start(pid: int) -> str | None:
    """The kernel's start time of ``pid`` (Linux /proc; None elsewhere): tells a reused pid apart."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()
    return fields[19] if len(fields) > 19 else None


def _process_state(pid: int) -> str | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat[stat.rindex(")") + 2 :].split()[0]


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` is a live (not zombie) process on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return _process_state(pid) != "Z"


@dataclass
class LockHolder:
    pid: int | None
    host: str | None
    start: str | None
    started: str | None
    command: str | None
    slurm_job: str | None = None

    @classmethod
    def read(cls, path: Path) -> LockHolder | None:
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(doc, dict):
            return None
        pid = doc.get("pid")
        return cls(
            pid if isinstance(pid, int) else None,
            doc.get("host"),
            doc.get("start"),
            doc.get("started"),
            doc.get("command"),
            doc.get("slurm_job"),
        )

    def stale(self) -> bool:
        """True when the holder is known to be gone: same host and its pid is dead (or reused),
        or an earlier incarnation of this very Slurm job (Slurm runs one at a time)."""
        job = os.environ.get("SLURM_JOB_ID")
        if (
            job
            and self.slurm_job == job
            and not (self.host == socket.gethostname() and self.pid == os.getpid())
        ):
            return True
        if self.pid is None or self.host != socket.gethostname():
            return False
        if not pid_alive(self.pid):
            return True
        now = _process_start(self.pid)
        return self.start is not None and now is not None and now != self.start

    def describe(self) -> str:
        return f"pid {self.pid} on host {self.host} since {self.started} ({self.command})"


class RunLock:
    """``with RunLock(run_dir):`` holds ``<run_dir>/run.lock`` or raises :class:`RunDirError`."""

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self.path = Path(run_dir) / LOCK_NAME
        self.held = False

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "start": _process_start(os.getpid()),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "command": " ".join(sys.argv)[:500],
            "slurm_job": os.environ.get("SLURM_JOB_ID"),
        }
        for _ in range(5):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                self._handle_existing()
                continue
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(me))
                f.flush()
                os.fsync(f.fileno())
            self.held = True
            return
        raise RunDirError(f"{self.path}: could not take the run lock (it keeps reappearing); try again.")

    def _handle_existing(self) -> None:
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return  # released meanwhile: try again
        holder = LockHolder.read(self.path)
        if holder is None:
            # Unreadable: a holder killed between creating and writing it, or one writing it now.
            if time.time() - self._mtime() < 10.0:
                time.sleep(0.2)
                return
            log.warning("%s: removing an unreadable lock file (%d bytes)", self.path, len(text))
            self._break(text)
            return
        if holder.stale():
            log.warning(
                "%s: removing a stale lock of %s (that process is gone)", self.path, holder.describe()
            )
            self._break(text)
            return
        self._refuse(holder)

    def check(self) -> None:
        """Raise :class:`RunDirError` if a live (or unverifiable) run holds the lock; takes nothing."""
        holder = LockHolder.read(self.path) if self.path.exists() else None
        if holder is not None and not holder.stale():
            self._refuse(holder)

    def _refuse(self, holder: LockHolder) -> None:
        if holder.host != socket.gethostname():
            raise RunDirError(
                f"{self.path.parent}: in use by {holder.describe()}; this host ({socket.gethostname()}) "
                f"cannot check that process. If that job is gone, delete {self.path}; else pick another "
                "hydra.run.dir."
            )
        raise RunDirError(
            f"{self.path.parent}: a run is in progress there ({holder.describe()}). Wait for it to finish, "
            "stop it, or pick another hydra.run.dir."
        )

    def _mtime(self) -> float:
        try:
            return self.path.stat().st_mtime
        except OSError:
            return 0.0

    def _break(self, text: str) -> None:
        """Remove the lock we judged stale, unless another process replaced it meanwhile."""
        aside = self.path.with_name(f"{LOCK_NAME}.{os.getpid()}.stale")
        try:
            os.rename(self.path, aside)  # one process wins this rename
        except FileNotFoundError:
            return
        try:
            if aside.read_text() != text:  # a fresh lock was taken in between: put it back
                with contextlib.suppress(FileExistsError):
                    os.link(aside, self.path)
        finally:
            with contextlib.suppress(OSError):
                aside.unlink()

    def release(self) -> None:
        if self.held:
            holder = LockHolder.read(self.path)
            if holder is not None and holder.pid == os.getpid():
                with contextlib.suppress(OSError):
                    self.path.unlink()
            self.held = False

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


# ---------------------------------------------------------------------- resume rules
def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def may_change(key: str) -> bool:
    return any(key == a or (a.endswith(".") and key.startswith(a)) for a in RESUME_MAY_CHANGE)


def config_differences(old: dict, new: dict) -> list[str]:
    """``key: checkpoint value -> new value`` for every key outside :data:`RESUME_MAY_CHANGE`
    that differs (or exists on one side only)."""
    a, b = flatten(old), flatten(new)
    a = {**{k: v for k, v in DEFAULTS_OF_NEWER_KEYS.items() if k in b}, **a}
    missing = object()
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key, missing), b.get(key, missing)
        if va == vb or may_change(key):
            continue
        show = lambda v: "(absent)" if v is missing else json.dumps(v, default=str)  # noqa: E731
        out.append(f"{key}: {show(va)} -> {show(vb)}")
    return out


def resume_mode(value) -> str:
    """``trainer.resume`` as ``"true"``, ``"false"`` or ``"auto"``."""
    if value is True or value is False:
        return str(value).lower()
    if isinstance(value, str) and value.lower() in ("true", "false", "auto"):
        return value.lower()
    raise ConfigError(
        f"deep-irl-train: trainer.resume={value!r} is not allowed: expected true, false or auto"
    )


@dataclass
class Start:
    """What :func:`prepare` decided: resume from ``checkpoint`` (its metadata) or start fresh."""

    checkpoint: Path | None = None
    meta: dict | None = None


def prepare(run_dir: Path, config: dict, resume: str, overwrite: bool, main: bool = True) -> Start:
    """Apply the run-directory rules (the caller holds the lock); returns where to start from.

    ``config`` is the new run's resolved config; ``main`` is False on data-parallel ranks > 0
    (they only read).
    """
    ckpt_dir = run_dir / "checkpoints"
    last = ckpt_dir / "last.safetensors"
    if main:
        for folder, names in ((ckpt_dir, CHECKPOINTS), (run_dir, ("metrics.json", "config.yaml"))):
            for name in names:
                for p in remove_stale_temporaries(folder, name):
                    log.warning("removed %s (a temporary left by a killed write)", p)
    if resume != "false" and overwrite:
        raise ConfigError(
            f"deep-irl-train: trainer.resume={resume} and overwrite=true contradict each other; pass one"
        )
    if resume == "true" and not last.exists():
        raise RunDirError(
            f"{last}: no checkpoint to resume (trainer.resume=true). Check hydra.run.dir (a typo starts "
            "nowhere), or use trainer.resume=auto to resume when a checkpoint exists and start fresh otherwise."
        )
    if resume != "false" and last.exists():
        meta = read_metadata(last)
        diffs = config_differences(meta.get("config") or {}, config)
        if diffs:
            raise RunDirError(
                f"{last}: cannot resume: the config differs from the checkpoint's in keys that define the "
                f"experiment: {'; '.join(diffs)}. Resume with the run's own settings (its config.yaml), or "
                "start a new run in another hydra.run.dir. A resume may change only: "
                f"{', '.join(RESUME_MAY_CHANGE)}."
            )
        return Start(last, meta)
    held = [p for p in (*[ckpt_dir / n for n in CHECKPOINTS], run_dir / "metrics.json") if p.exists()]
    if held and not overwrite:
        raise RunDirError(
            f"{run_dir}: holds a {_describe_run(run_dir, last)} ({', '.join(p.name for p in held)}). "
            f"{_ways_on(last, config)}replace it with overwrite=true, or pick another hydra.run.dir."
        )
    if held and main:
        removed = []
        for name in RUN_OUTPUTS:
            p = run_dir / name
            if p.is_dir():
                shutil.rmtree(p)
                removed.append(name + "/")
            elif p.exists():
                p.unlink()
                removed.append(name)
        log.warning("overwrite=true: removed the previous run's %s in %s", ", ".join(removed), run_dir)
        stale = [n for n in DERIVED_OUTPUTS if (run_dir / n).exists()]
        stale += sorted(p.name for p in run_dir.glob("eval_*.json"))
        if stale:
            log.warning("left %s from the previous run: they describe the replaced model", ", ".join(stale))
    return Start()


def preflight(run_dir: Path, config: dict, resume: str, overwrite: bool) -> None:
    """The read-only part of the rules (lock, resume, overwrite, config comparison): raises what
    :func:`prepare` would, without taking the lock or touching a file. ``deep-irl-train`` runs it
    before Hydra writes its ``.hydra/`` record and log into the directory, so that a refused
    command leaves a previous run's directory exactly as it was."""
    RunLock(run_dir).check()
    prepare(run_dir, config, resume, overwrite, main=False)


def _ways_on(last: Path, config: dict) -> str:
    """``Continue it with trainer.resume=true, `` where that would work with this command's
    config; else why it would not (the start of the run directory's way-out sentence)."""
    if not last.exists():
        return "It has no last.safetensors to resume from: "
    try:
        old = read_metadata(last).get("config") or {}
    except (ValueError, OSError):
        return "Its last checkpoint is unreadable: "
    if ((old.get("trainer") or {}).get("algorithm")) == "apprenticeship":
        return "The apprenticeship baseline does not resume: "
    diffs = config_differences(old, config)
    if diffs:
        more = f" and {len(diffs) - 2} more" if len(diffs) > 2 else ""
        return f"It cannot be resumed with this config ({'; '.join(diffs[:2])}{more}): "
    return "Continue it with trainer.resume=true (trainer.steps=<more> to train longer), "


def _describe_run(run_dir: Path, last: Path) -> str:
    if not last.exists():
        return "finished run" if (run_dir / "metrics.json").exists() else "run"
    try:
        meta = read_metadata(last)
    except (ValueError, OSError):
        return "run (its last checkpoint is unreadable)"
    step = meta.get("step")
    steps = ((meta.get("config") or {}).get("trainer") or {}).get("steps")
    state = "finished run" if (run_dir / "metrics.json").exists() and step == steps else "unfinished run"
    return f"{state} at step {step} of {steps}"
