"""``python -m deep_irl``: the list of commands; ``python -m deep_irl COMMAND [overrides]`` runs one
(the same as the ``deep-irl-COMMAND`` script, e.g. ``python -m deep_irl train debug=fast``)."""

from __future__ import annotations

import importlib
import sys

# command -> (module with main(), what it does)
COMMANDS = {
    "data": ("deep_irl.app.dataset", "a validated dataset from a robot's map and recordings (CSV, bags)"),
    "train": ("deep_irl.app.train", "train a reward network on a dataset"),
    "eval": ("deep_irl.app.evaluate", "evaluate a trained run on a split; drive highway runs closed loop"),
    "export": ("deep_irl.app.export", "export a run for planners: ONNX, weights, model card"),
    "costmap": (
        "deep_irl.app.costmap",
        "map features -> a Nav2 cost map (.npy, .pgm + .yaml) with an export",
    ),
    "plan": ("deep_irl.app.plan", "a least-cost path on a cost map, or a car's path on a lattice export"),
    "primitives": ("deep_irl.app.primitives", "write a car's motion primitives in Nav2's lattice format"),
    "collect": ("deep_irl.app.collect", "collect highway-env drivers' demonstrations on the TTC lattice"),
    "worlds": ("deep_irl.app.worlds", "rebuild the benchmark datasets (ObjectWorld, BinaryWorld, ...)"),
}


def usage() -> str:
    lines = [
        "usage: python -m deep_irl COMMAND [key=value ...]   (or deep-irl-COMMAND [key=value ...])",
        "",
        "commands:",
    ]
    lines += [f"  {name:11s} deep-irl-{name:11s} {what}" for name, (_, what) in COMMANDS.items()]
    lines += ["", "Each command is a Hydra app: add --help for its settings, --cfg job to print them."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    sys.argv = [f"deep-irl-{name}", *rest]  # Hydra reads the command line from sys.argv
    module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
