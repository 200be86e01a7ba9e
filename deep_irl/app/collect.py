"""``deep-irl-collect``: demonstrations of highway-env's drivers on the TTC lattice (Hydra app).

    deep-irl-collect                                   # the shipped protocol: 4 styles x 3 densities x 67 episodes
    deep-irl-collect style=idm episodes=10 out=data    # a quick set of one style
    deep-irl-collect target_speeds=[10,15,20,25,30] collisions=absorbing lane_changes=root

One dataset per style, ``<out>/highway_<style>.npz`` (:func:`deep_irl.envs.demos.collect_style`;
the mapping from a driver's behaviour to meta-actions is :func:`deep_irl.envs.drivers.meta_action`,
docs/highway.md), written atomically and read back (validated), and the collection summaries in
``<out>/highway_drivers_summary.json``. Training seeds start at ``seed``; evaluation seeds
(100000, ...) are never collected. The settings recorded in each file's ``meta`` (target speeds,
collision and lane-change rules) are what ``experiment=highway_drivers`` checks when it loads it.
"""

from __future__ import annotations

import json
import logging
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from deep_irl.app.commands import run_command
from deep_irl.app.common import CONF_DIR, display_path, resolve_path
from deep_irl.app.config import ConfigError, boolean, check_config, integer, one_of
from deep_irl.app.overrides import start_command
from deep_irl.files import atomic_write

log = logging.getLogger("deep_irl.collect")


def _positive_list(v) -> str | None:
    ok = (
        isinstance(v, list)
        and v
        and all(isinstance(x, int | float) and not isinstance(x, bool) and x > 0 for x in v)
    )
    return None if ok else "a non-empty list of numbers > 0"


def _speeds(v) -> str | None:
    return None if v is None else _positive_list(v)


def rules() -> dict:
    from deep_irl.envs.drivers import STYLES
    from deep_irl.envs.highway import COLLISION_RULES, LANE_CHANGE_RULES

    def styles(v) -> str | None:
        names = [v] if isinstance(v, str) else v
        ok = isinstance(names, list) and names and all(n in STYLES for n in names)
        return None if ok else f"one of {', '.join(STYLES)} or a list of them"

    return {
        "style": styles,
        "densities": _positive_list,
        "episodes": integer(1),
        "seed": integer(0),
        "target_speeds": _speeds,
        "collisions": one_of(*COLLISION_RULES),
        "lane_changes": one_of(*LANE_CHANGE_RULES),
        "traffic": boolean,
        "keep_crashed": boolean,
        "workers": integer(1),
    }


def collect_one(style: str, settings: dict, out: str) -> dict:
    """Collect, save (atomically), read back and summarise one style (a worker's job)."""
    from deep_irl.data import load_dataset
    from deep_irl.envs.demos import collect_style

    every = max(1, settings["episodes"] // 5)
    calls = {"n": 0}

    def progress(line: str) -> None:  # a line every fifth of each density's episodes
        calls["n"] += 1
        if calls["n"] % every == 0 or calls["n"] % settings["episodes"] == 0:
            print(f"  {line}", flush=True)

    ds, summary = collect_style(style, progress=progress, **settings)
    path = Path(out) / f"highway_{style}.npz"
    ds.save(path)
    load_dataset(path)  # validates what was written
    summary["output"] = str(path)
    summary["bytes"] = os.path.getsize(path)
    print(
        f"{style}: {summary['decisions']} decisions, crashed seeds {summary['crashed_seeds']} -> "
        f"{display_path(path)} ({summary['bytes'] / 1e6:.2f} MB, {summary['wall_s']:.0f} s)",
        flush=True,
    )
    return summary


def run_collect(cfg: DictConfig) -> list[dict]:
    """Collect every style of ``cfg.style`` into ``cfg.out``; returns the summaries."""
    check_config(cfg, rules(), "deep-irl-collect")
    values = OmegaConf.to_container(cfg, resolve=True)
    styles = [values["style"]] if isinstance(values["style"], str) else list(values["style"])
    if len(set(styles)) != len(styles):
        raise ConfigError(f"deep-irl-collect: style={styles} names a style twice")
    out = resolve_path(values["out"])
    out.mkdir(parents=True, exist_ok=True)
    speeds = values["target_speeds"]
    settings = {
        "densities": [float(d) for d in values["densities"]],
        "episodes": int(values["episodes"]),
        "seed": int(values["seed"]),
        "keep_crashed": bool(values["keep_crashed"]),
        "target_speeds": None if speeds is None else [float(v) for v in speeds],
        "collisions": str(values["collisions"]),
        "lane_changes": str(values["lane_changes"]),
        "traffic": bool(values["traffic"]),
    }
    log.info(
        "collecting %s: %d episodes x densities %s from seed %d into %s",
        ", ".join(styles),
        settings["episodes"],
        settings["densities"],
        settings["seed"],
        display_path(out),
    )
    workers = min(int(values["workers"]), len(styles))
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            summaries = list(
                pool.map(collect_one, styles, [settings] * len(styles), [str(out)] * len(styles))
            )
    else:
        summaries = [collect_one(s, settings, str(out)) for s in styles]
    summary_path = out / "highway_drivers_summary.json"
    with atomic_write(summary_path) as tmp:
        Path(tmp).write_text(json.dumps(summaries, indent=2))
    print(f"summary: {display_path(summary_path)}")
    return summaries


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="collect")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_collect, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-collect``."""
    start_command("deep-irl-collect", "collect", log)
    _hydra_main()


if __name__ == "__main__":
    main()
