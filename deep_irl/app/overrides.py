"""Settings a command does not know are refused by name, in every command (one rule, here).

Hydra's struct mode refuses ``key=value`` for a key the config lacks, with a message that then
suggests ``+key=value``, and ``+key=value`` / ``++key=value`` add any key without a word (a
misspelt ``+driving.lanes_count=4`` ran on the default). Before Hydra starts, every command
composes its config with the command line's config-group choices only (``experiment=...``,
``model=conv``, the user's ``--config-dir`` groups) and checks each setting the command line
names:

* ``key=value``, ``~key``: the key must be in that config;
* ``+key=value``, ``++key=value``: the key must be in it, or go under a mapping the config leaves
  open (an empty ``{}``, such as deep-irl-costmap's ``extra_layers``: ``+extra_layers.grass=...``).

A refused setting is one line naming the key and the settings its group does have (exit code 2);
``hydra.*`` settings and config groups are Hydra's to check.
"""

from __future__ import annotations

import difflib
import logging
import os
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from omegaconf import DictConfig

from deep_irl.app.common import CONF_DIR
from deep_irl.app.config import ConfigError

#: Hydra's command-line flags that take a value (the value is not an override)
_FLAGS_WITH_VALUE = {"--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd", "--package", "-p"}
_INFO_FLAGS = ("-h", "--help", "--hydra-help", "-i", "--info", "--shell-completion", "-sc")


def split_command_line(argv: Sequence[str]) -> tuple[list[str], str | None]:
    """(the overrides, the ``--config-dir``) of a command line."""
    overrides, config_dir, skip = [], None, False
    for i, a in enumerate(argv):
        if skip:
            skip = False
            continue
        if a in _FLAGS_WITH_VALUE:
            skip = True
            if a in ("--config-dir", "-cd") and i + 1 < len(argv):
                config_dir = argv[i + 1]
        elif a.startswith("--config-dir="):
            config_dir = a.split("=", 1)[1]
        elif a in ("--cfg", "-c"):
            skip = i + 1 < len(argv) and argv[i + 1] in ("job", "hydra", "all")
        elif not a.startswith("-"):
            overrides.append(a)
    return overrides, config_dir


def _search_dirs(overrides: Sequence[str], config_dir: str | os.PathLike | None) -> list[Path]:
    dirs = [Path(CONF_DIR)]
    if config_dir is not None:
        dirs.append(Path(config_dir).expanduser().resolve())
    for o in overrides:
        if o.startswith("hydra.searchpath="):
            for item in o.split("=", 1)[1].strip("[]").split(","):
                item = item.strip().strip("'\"")
                if item.startswith("file://"):
                    dirs.append(Path(item[len("file://") :]))
    return dirs


def _is_group(name: str, dirs: Sequence[Path]) -> bool:
    rel = name.replace(".", "/")
    return any((d / rel).is_dir() for d in dirs)


def _node(cfg: DictConfig, key: str):
    """The node at ``key`` (dotted), or None when some part of it is not there."""
    node = cfg
    for part in key.split("."):
        if not isinstance(node, DictConfig) or part not in node.keys():
            return None
        node = node._get_node(part)
    return node


def _has(cfg: DictConfig, key: str) -> bool:
    parent_key, _, leaf = key.rpartition(".")
    parent = _node(cfg, parent_key) if parent_key else cfg
    return isinstance(parent, DictConfig) and leaf in parent.keys()


def unknown_settings(
    command: str, base: DictConfig, overrides: Sequence[str], dirs: Sequence[Path]
) -> list[str]:
    """One message per override of ``overrides`` that names a setting ``base`` (the command's
    config composed with the config-group choices) does not have (module docstring)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except Exception:  # noqa: BLE001 - a malformed override: Hydra's own message says what is wrong
        return []
    out = []
    for o in parsed:
        key = o.key_or_group
        if key == "hydra" or key.startswith(("hydra.", "hydra/")) or "[" in key or o.package is not None:
            continue
        if "/" in key or _is_group(key, dirs):
            continue
        if _has(base, key):
            continue
        parent_key = key.rpartition(".")[0]
        parent = _node(base, parent_key) if parent_key else base
        if (o.is_add() or o.is_force_add()) and isinstance(parent, DictConfig) and len(parent.keys()) == 0:
            continue  # an open mapping ({}), e.g. +extra_layers.grass=layer.png
        out.append(describe_unknown(command, base, key, o.input_line))
    return out


def describe_unknown(command: str, base: DictConfig, key: str, given: str) -> str:
    """``<command>: driving.lanes_count (in '+driving.lanes_count=4') is not a setting of
    <command>; driving has: episodes, seed, ...``, with the closest known key when there is one."""
    parts = key.split(".")
    depth = 0
    node = base
    while depth < len(parts) - 1 and isinstance(node, DictConfig) and parts[depth] in node.keys():
        child = _node(node, parts[depth])
        if not isinstance(child, DictConfig):
            break
        node, depth = child, depth + 1
    group = ".".join(parts[:depth])
    known = [str(k) for k in node.keys()] if isinstance(node, DictConfig) else []
    where = f"{group} has" if group else "its top-level settings are"
    prefix = f"{group}." if group else ""
    close = difflib.get_close_matches(".".join(parts[depth:]), known, n=1)
    hint = f" Did you mean {prefix}{close[0]}?" if close else ""
    return (
        f"{command}: {key} (in {given!r}) is not a setting of {command}; {where}: {', '.join(known)}.{hint} "
        f"({command} --help lists every setting.)"
    )


def compose_base(
    config_name: str, overrides: Sequence[str], config_dir: str | os.PathLike | None
) -> tuple[DictConfig, list[Path]] | None:
    """The command's config with the command line's config-group choices only (and its search
    path), or None when Hydra itself would refuse them (it then says why)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser

    dirs = _search_dirs(overrides, config_dir)
    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except Exception:  # noqa: BLE001 - Hydra reports malformed overrides itself
        return None
    groups = [
        o.input_line
        for o in parsed
        if o.key_or_group.startswith("hydra/") or ("/" in o.key_or_group or _is_group(o.key_or_group, dirs))
    ]
    groups = [g for g in groups if not g.startswith("hydra/")]
    if config_dir is not None:
        groups.append(f"hydra.searchpath=[file://{Path(config_dir).expanduser().resolve()}]")
    groups += [o for o in overrides if o.startswith("hydra.searchpath=")]
    was = GlobalHydra.instance().is_initialized()
    if was:
        return None  # inside a running Hydra app: the command line was checked before it started
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=groups)
    except Exception:  # noqa: BLE001 - a bad group choice: Hydra's own message says which
        return None
    finally:
        GlobalHydra.instance().clear()
    return cfg, dirs


def check_overrides(
    command: str, config_name: str, overrides: Sequence[str], config_dir: str | os.PathLike | None = None
) -> None:
    """Raise :class:`~deep_irl.app.config.ConfigError` for the first setting of ``overrides`` the
    command does not have (module docstring)."""
    if not any(not o.startswith(("hydra.", "hydra/")) and "=" in o or o.startswith("~") for o in overrides):
        return
    got = compose_base(config_name, overrides, config_dir)
    if got is None:
        return
    problems = unknown_settings(command, got[0], overrides, got[1])
    if problems:
        raise ConfigError(problems[0])


def check_command_line(command: str, config_name: str, argv: Sequence[str]) -> None:
    """:func:`check_overrides` for a command line (``sys.argv[1:]``); skipped for ``--help`` and
    the other flags that run nothing."""
    if any(a in _INFO_FLAGS or a.startswith(("--info", "--shell-completion")) for a in argv):
        return
    overrides, config_dir = split_command_line(argv)
    check_overrides(command, config_name, overrides, config_dir)


def print_error(logger: str, message: str) -> None:
    """One error line formatted as Hydra's log lines, for refusals before Hydra starts."""
    stamp = datetime.now().strftime("%Y-%m-%d %H:%M:%S,%f")[:-3]
    print(f"[{stamp}][{logger}][ERROR] - {message}", flush=True)


def start_command(
    command: str, config_name: str, log: logging.Logger, argv: Sequence[str] | None = None
) -> None:
    """What every command does before Hydra starts: refuse a setting it does not know (module
    docstring), one line naming it and exit code 2 (the commands' bad-input code)."""
    try:
        check_command_line(command, config_name, sys.argv[1:] if argv is None else argv)
    except ConfigError as e:
        print_error(log.name, str(e))
        sys.exit(2)
