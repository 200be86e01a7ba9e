"""A summary of every multirun: one table of each job's overrides and held-out metrics.

``SweepSummary`` is a Hydra callback (registered in ``conf/hydra/default.yaml``): when a multirun
ends (``-m``, any launcher: basic, joblib, submitit local / Slurm; any sweeper: basic, Optuna) it
reads every job directory under ``hydra.sweep.dir`` and writes there

* ``summary.md``: a Markdown table, one row per job: the overrides that differ between jobs, the
  job's status and its validation / test metrics; the best job by ``optimized_metric`` is marked;
* ``summary.json``: the same in full (every override and every metric of each job).

The callback runs in the process that launched the sweep, after the launcher has returned every
job (on Slurm: the submitting process, which waits for the array). ``summarize_sweep(dir)`` builds
the same files after the fact, e.g. for a sweep whose submitting process was stopped, or while
jobs are still running::

    python -m deep_irl.app.sweeps outputs/multirun/train/navigation/2025-01-01_12-00-00

A job is a directory below the sweep directory holding ``.hydra/overrides.yaml`` (Hydra's record
of the job's overrides) or ``metrics.json`` (written by ``train()`` when the job finishes).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from deep_irl.files import atomic_write

log = logging.getLogger("deep_irl.sweeps")

SUMMARY_MD = "summary.md"
SUMMARY_JSON = "summary.json"
# Directories below a sweep that are never jobs: submitit's pickles and logs, Hydra's own records.
_SKIP_DIRS = {".submitit", ".hydra"}
# Metrics shown in the Markdown table when no columns are given: held-out float metrics and time.
_TABLE_PREFIXES = ("val/", "test/")
_MAXIMIZE_HINTS = ("success", "accuracy", "reach_rate", "return")


# ---------------------------------------------------------------------- reading a sweep
def _load_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return None


def _find_job_dirs(sweep_dir: Path) -> list[Path]:
    """Every job directory below ``sweep_dir`` (any ``hydra.sweep.subdir``, nested or not)."""
    found: list[Path] = []
    for root, dirs, files in os.walk(sweep_dir):
        dirs[:] = sorted(d for d in dirs if d not in _SKIP_DIRS)
        here = Path(root)
        if here == sweep_dir:
            continue
        if "metrics.json" in files or (here / ".hydra" / "overrides.yaml").is_file():
            found.append(here)
            dirs[:] = []  # a job's own folders hold no further jobs
    return found


def _split_override(text: str) -> tuple[str, str]:
    """``"optim.lr=0.01"`` -> ``("optim.lr", "0.01")``; ``"~key"`` -> ``("~key", "")``."""
    key, sep, value = text.partition("=")
    return (key, value) if sep else (text, "")


def _job_number(job_dir: Path, hydra_cfg: Any, fallback: int) -> int:
    num = hydra_cfg.get("hydra", {}).get("job", {}).get("num") if isinstance(hydra_cfg, dict) else None
    if isinstance(num, int):
        return num
    try:
        return int(job_dir.name)
    except ValueError:
        return fallback


def _read_job(sweep_dir: Path, job_dir: Path, index: int) -> dict[str, Any]:
    """One job's record: number, directory, status, overrides and metrics."""
    hydra_cfg = _load_yaml(job_dir / ".hydra" / "hydra.yaml")
    overrides = _load_yaml(job_dir / ".hydra" / "overrides.yaml") or []
    job_id = None
    if isinstance(hydra_cfg, dict):
        raw_id = hydra_cfg.get("hydra", {}).get("job", {}).get("id")
        job_id = None if raw_id in (None, "???") else str(raw_id)
    metrics: dict[str, Any] = {}
    status = "missing"  # started (Hydra wrote .hydra/) but no metrics.json: failed, or still running
    metrics_file = job_dir / "metrics.json"
    if metrics_file.is_file():
        try:
            metrics = json.loads(metrics_file.read_text()).get("metrics", {})
            status = "completed"
        except (OSError, json.JSONDecodeError, AttributeError):
            status = "unreadable"
    return {
        "job": _job_number(job_dir, hydra_cfg, index),
        "dir": str(job_dir.relative_to(sweep_dir)),
        "job_id": job_id,
        "status": status,
        "overrides": [str(o) for o in overrides],
        "metrics": metrics,
    }


def _sweep_settings(job_dirs: Sequence[Path]) -> dict[str, Any]:
    """What the first job saved of the sweep: ``optimized_metric``, the sweeper's direction and
    search-space keys, the launcher's and the sweeper's classes."""
    for job_dir in job_dirs:
        cfg = _load_yaml(job_dir / ".hydra" / "config.yaml")
        hcfg = _load_yaml(job_dir / ".hydra" / "hydra.yaml")
        if not isinstance(cfg, dict) or not isinstance(hcfg, dict):
            continue
        hydra_node = hcfg.get("hydra") or {}
        sweeper = hydra_node.get("sweeper") or {}
        params = sweeper.get("params") or {}
        metric = cfg.get("optimized_metric") or None
        return {
            "metric": None if metric is None else str(metric),
            "direction": _normalize_direction(sweeper.get("direction")),
            "search_keys": [str(k) for k in params] if isinstance(params, dict) else [],
            "launcher": (hydra_node.get("launcher") or {}).get("_target_"),
            "sweeper": sweeper.get("_target_"),
        }
    return {"metric": None, "direction": None, "search_keys": [], "launcher": None, "sweeper": None}


def _normalize_direction(direction: Any) -> str | None:
    """``"minimize"`` / ``"maximize"`` from a string, an Optuna ``Direction`` or a one-item list."""
    if isinstance(direction, (list, tuple)) or OmegaConf.is_list(direction):
        direction = direction[0] if len(direction) == 1 else None  # multi-objective: no single best
    if direction is None:
        return None
    name = getattr(direction, "name", direction)
    name = str(name).lower()
    return name if name in ("minimize", "maximize") else None


def guess_direction(metric: str) -> str:
    """Rates and accuracies are maximised; losses, NLL, distances and EVD minimised."""
    return "maximize" if any(h in metric for h in _MAXIMIZE_HINTS) else "minimize"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# ---------------------------------------------------------------------- building the summary
def summarize_sweep(
    sweep_dir: str | os.PathLike,
    *,
    metric: str | None = None,
    direction: str | None = None,
    columns: Sequence[str] | None = None,
    write: bool = True,
) -> dict[str, Any]:
    """Collect every job of a sweep directory; write ``summary.md`` and ``summary.json`` there.

    ``metric`` (default: the jobs' ``optimized_metric``) picks the best job, in ``direction``
    (default: the Optuna sweeper's, else guessed from the name). ``columns`` are the metric keys of
    the Markdown table (default: the optimised metric, every float ``val/*`` and ``test/*`` metric and
    ``train_seconds``). Returns the summary as written to ``summary.json``.
    """
    root = Path(sweep_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"no sweep directory {root}")
    job_dirs = _find_job_dirs(root)
    saved = _sweep_settings(job_dirs)
    search_keys = saved["search_keys"]
    metric = metric or saved["metric"]
    direction = _normalize_direction(direction) or saved["direction"]
    if metric and direction is None:
        direction = guess_direction(metric)
    jobs = sorted((_read_job(root, d, i) for i, d in enumerate(job_dirs)), key=lambda j: (j["job"], j["dir"]))

    # overrides: those every job shares are listed once, those that differ become table columns
    parsed = [dict(_split_override(o) for o in j["overrides"]) for j in jobs]
    for job, ov in zip(jobs, parsed, strict=True):
        job["params"] = ov
    keys: list[str] = []
    for ov in parsed:
        keys += [k for k in ov if k not in keys]
    # swept: the sweeper's search space (hydra.sweeper.params) and whatever differs between jobs
    swept = [k for k in keys if k in search_keys or len({ov.get(k) for ov in parsed}) > 1]
    common = {k: parsed[0][k] for k in keys if k not in swept} if parsed else {}

    best = None
    if metric:
        scored = [
            j
            for j in jobs
            if _is_number(j["metrics"].get(metric)) and not math.isnan(float(j["metrics"][metric]))
        ]
        if scored:
            pick = min if direction == "minimize" else max
            b = pick(scored, key=lambda j: float(j["metrics"][metric]))
            best = {"job": b["job"], "dir": b["dir"], "value": b["metrics"][metric], "params": b["params"]}

    if columns is None:
        columns = [metric] if metric else []
        for j in jobs:
            for k, v in j["metrics"].items():
                if k.startswith(_TABLE_PREFIXES) and isinstance(v, float) and k not in columns:
                    columns.append(k)
        if any("train_seconds" in j["metrics"] for j in jobs):
            columns.append("train_seconds")

    optuna_results = _load_yaml(root / "optimization_results.yaml")
    summary: dict[str, Any] = {
        "sweep_dir": str(root.resolve()),
        "n_jobs": len(jobs),
        "n_completed": sum(j["status"] == "completed" for j in jobs),
        "launcher": saved["launcher"],
        "sweeper": saved["sweeper"],
        "optimized_metric": metric,
        "direction": direction if metric else None,
        "best": best,
        "swept": swept,
        "common_overrides": common,
        "columns": list(columns),
        "optuna": optuna_results if isinstance(optuna_results, dict) else None,
        "jobs": jobs,
    }
    if write:
        _write_atomic(root / SUMMARY_JSON, json.dumps(summary, indent=2, default=str, allow_nan=True))
        _write_atomic(root / SUMMARY_MD, to_markdown(summary))
    return summary


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def _fmt_value(v: str | None) -> str:
    """An override's value for the table: long floats (Optuna's proposals) to 4 significant digits."""
    if v is None:
        return ""
    try:
        f = float(v)
    except ValueError:
        return _fmt(v)
    return _fmt(v) if len(v) <= 8 or not math.isfinite(f) else f"{f:.4g}"


def to_markdown(summary: dict[str, Any]) -> str:
    """The summary as a Markdown page: settings, best job, then one table row per job."""
    metric, best, columns, swept = (
        summary["optimized_metric"],
        summary["best"],
        summary["columns"],
        summary["swept"],
    )
    lines = [
        f"# Sweep summary: {Path(summary['sweep_dir']).name}",
        "",
        f"- sweep directory: `{summary['sweep_dir']}`",
        f"- jobs: {summary['n_jobs']} ({summary['n_completed']} completed)",
    ]
    classes = [str(c).rsplit(".", 1)[-1] for c in (summary.get("launcher"), summary.get("sweeper")) if c]
    if classes:
        lines.append(f"- launcher / sweeper: {' / '.join(classes)}")
    if summary["common_overrides"]:
        common = " ".join(f"{k}={v}" if v else k for k, v in summary["common_overrides"].items())
        lines.append(f"- overrides of every job: `{common}`")
    if metric:
        lines.append(f"- optimized metric: `{metric}` ({summary['direction']})")
        if best is not None:
            params = " ".join(f"{k}={best['params'][k]}" for k in swept if k in best["params"])
            lines.append(f"- best: job {best['job']} (`{best['dir']}`), {metric} = {_fmt(best['value'])}")
            if params:
                lines.append(f"  with `{params}`")
    lines.append("")
    # submitit's job ids (Slurm: <array id>_<task>) name the log folders under .submitit/
    show_ids = "submitit" in str(summary.get("launcher"))
    header = ["job", *(["job id"] if show_ids else []), *swept, "status", *columns]
    lines.append("| " + " | ".join(header) + " |")
    n_text = len(header) - len(columns)
    lines.append("|" + "|".join("---" if i < n_text else "---:" for i in range(len(header))) + "|")
    for j in summary["jobs"]:
        mark = " *" if best is not None and j["dir"] == best["dir"] else ""
        cells = [f"{j['job']}{mark}", *([_fmt(j["job_id"])] if show_ids else [])]
        cells += [*(_fmt_value(j["params"].get(k)) for k in swept), j["status"]]
        cells += [_fmt(j["metrics"].get(c)) for c in columns]
        lines.append("| " + " | ".join(cells) + " |")
    if best is not None:
        lines += ["", "`*` best job by the optimized metric."]
    return "\n".join(lines) + "\n"


def _write_atomic(path: Path, text: str) -> None:
    with atomic_write(path) as tmp:
        Path(tmp).write_text(text)


# ---------------------------------------------------------------------- the Hydra callback
class SweepSummary(Callback):
    """Hydra callback: ``summary.md`` and ``summary.json`` in the sweep directory of every multirun."""

    def __init__(self, metric: str | None = None, direction: str | None = None, columns: Any = None) -> None:
        self.metric = metric or None
        self.direction = direction or None
        self.columns = list(columns) if columns else None

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Summarise ``hydra.sweep.dir``; a failure here is logged and never fails the sweep."""
        try:
            sweep_dir = Path(str(config.hydra.sweep.dir))
            metric = self.metric or OmegaConf.select(config, "optimized_metric", default=None)
            direction = self.direction or _normalize_direction(
                OmegaConf.select(config, "hydra.sweeper.direction", default=None)
            )
            summary = summarize_sweep(sweep_dir, metric=metric, direction=direction, columns=self.columns)
        except Exception:  # the jobs' results are on disk; `python -m deep_irl.app.sweeps` redoes this
            log.exception("could not write the sweep summary")
            return
        msg = f"sweep summary: {sweep_dir / SUMMARY_MD} ({summary['n_completed']}/{summary['n_jobs']} jobs completed)"
        if summary["best"] is not None:
            msg += f"; best job {summary['best']['job']}: {metric} = {_fmt(summary['best']['value'])}"
        log.info(msg)


# ---------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m deep_irl.app.sweeps SWEEP_DIR``: (re)write and print a sweep's summary."""
    parser = argparse.ArgumentParser(prog="python -m deep_irl.app.sweeps", description=main.__doc__)
    parser.add_argument("sweep_dir", help="a multirun's sweep directory (hydra.sweep.dir)")
    parser.add_argument(
        "--metric", help="metric that picks the best job (default: the jobs' optimized_metric)"
    )
    parser.add_argument(
        "--direction", choices=["minimize", "maximize"], help="default: the sweeper's, or guessed"
    )
    parser.add_argument("--columns", nargs="+", help="metric keys of the table (default: val/*, test/*)")
    parser.add_argument(
        "--no-write", action="store_true", help="print only; leave the sweep directory as it is"
    )
    args = parser.parse_args(argv)
    try:
        summary = summarize_sweep(
            args.sweep_dir,
            metric=args.metric,
            direction=args.direction,
            columns=args.columns,
            write=not args.no_write,
        )
    except FileNotFoundError as e:
        parser.error(str(e))
    print(to_markdown(summary), end="")
    if not args.no_write:
        print(f"\nwrote {Path(args.sweep_dir) / SUMMARY_MD} and {SUMMARY_JSON}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
