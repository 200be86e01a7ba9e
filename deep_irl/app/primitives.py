"""``deep-irl-primitives``: write a car's motion primitives in Nav2's lattice format (Hydra app).

    deep-irl-primitives out=car16.json
    deep-irl-primitives headings=8 turning_radius=2.5 grid_resolution=0.05 reverse=true out=robot.json

The file (:func:`deep_irl.mdp.primitives.generate_primitives`: straights and arcs of at least the
turning radius between lattice headings, optional reverse copies) reads back with
:func:`~deep_irl.mdp.primitives.read_primitives` and in Nav2's Smac state lattice planner.
"""

from __future__ import annotations

import logging

import hydra
from omegaconf import DictConfig

from deep_irl.app.commands import run_command
from deep_irl.app.common import CONF_DIR, display_path, resolve_path
from deep_irl.app.overrides import start_command
from deep_irl.mdp.primitives import generate_primitives, read_primitives

log = logging.getLogger("deep_irl.primitives")


def run_primitives(cfg: DictConfig) -> dict:
    """Generate, write (atomically), read back (validates) and summarise a primitive file."""
    ps = generate_primitives(
        int(cfg.headings),
        float(cfg.turning_radius),
        float(cfg.grid_resolution),
        turns=tuple(int(t) for t in cfg.turns),
        reverse=bool(cfg.reverse),
        reverse_turns=bool(cfg.reverse_turns),
        search_cells=int(cfg.search_cells),
    )
    out = resolve_path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ps.save(out)
    back = read_primitives(out)
    lengths = back.length_cells * back.grid_resolution
    print(
        f"wrote {len(back)} primitives ({back.motion_model}, {back.n_headings} headings, {back.max_per_heading} per "
        f"heading, turning radius >= {back.turning_radius} m, lengths {lengths.min():.3g}-{lengths.max():.3g} m) "
        f"to {display_path(out)}\nsha256 {back.sha256}"
    )
    return {"path": str(out), "primitives": len(back), "sha256": back.sha256}


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="primitives")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_primitives, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-primitives``."""
    start_command("deep-irl-primitives", "primitives", log)
    _hydra_main()


if __name__ == "__main__":
    main()
