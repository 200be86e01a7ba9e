"""``python -m deep_irl``: the list of commands; ``python -m deep_irl COMMAND [overrides]`` runs one
(the same as the ``deep-irl-COMMAND`` script, e.g. ``python -m deep_irl train debug=fast``)."""

from __future__ import annotations

import importlib
import sys

# command -> (module with main(), what it does)
COMMANDS = {
    "train": ("deep_irl.app.train", "train a reward network (Hydra; deep-irl-train)"),
    "eval": (
        "deep_irl.app.evaluate",
        "evaluate a trained run on a split, drive lattice runs (deep-irl-eval)",
    ),
    "export": (
        "deep_irl.app.export",
        "export a run for planners: ONNX, weights, model card (deep-irl-export)",
    ),
    "costmap": ("deep_irl.app.costmap", "map features -> a Nav2 cost map with an export (deep-irl-costmap)"),
    "primitives": (
        "deep_irl.app.primitives",
        "write a car's motion primitives in Nav2's lattice format (deep-irl-primitives)",
    ),
}


def usage() -> str:
    lines = [
        "usage: python -m deep_irl COMMAND [key=value ...]   (or deep-irl-COMMAND [key=value ...])",
        "",
        "commands:",
    ]
    lines += [f"  {name:11s} {what}" for name, (_, what) in COMMANDS.items()]
    lines += ["", "Each command is a Hydra app: add --help for its config, --cfg job to print it."]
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
