"""Config checks that run as soon as a config is composed, before any data is loaded.

Hydra already refuses unknown keys (the configs are in struct mode); this module checks the
values: ``trainer.steps=abc``, ``optim.lr=fast``, ``trainer.device=gpu``, ``data.split=[1.0]``
fail at once with a :class:`ConfigError` naming the key, the value (on one line) and what is
allowed. The rules are a table (``TRAIN_RULES``): one line per key, read by :func:`check_config`.
The planner group is checked where it is made, by :class:`~deep_irl.planning.PlannerSpec`
(:func:`deep_irl.app.common.planner_spec`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from deep_irl.envs.drivers import STYLES
from deep_irl.envs.policies import CHOICES
from deep_irl.errors import SettingError


class ConfigError(ValueError):
    """A config value is not allowed; the message names the key, the value and what is allowed."""


# A rule returns None when the value is fine, else what is allowed (for the message).
Rule = Callable[[object], str | None]


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)) and math.isfinite(float(v))


def integer(lo: int | None = None, nullable: bool = False) -> Rule:
    def rule(v):
        if v is None and nullable:
            return None
        if _is_int(v) and (lo is None or v >= lo):
            return None
        what = "an integer" if lo is None else f"an integer >= {lo}"
        return what + (" or null" if nullable else "")

    return rule


def number(lo: float | None = None, hi: float | None = None, lo_open=False, nullable=False) -> Rule:
    def rule(v):
        if v is None and nullable:
            return None
        ok = _is_num(v)
        if ok and lo is not None:
            ok = v > lo if lo_open else v >= lo
        if ok and hi is not None:
            ok = v <= hi
        if ok:
            return None
        bounds = []
        if lo is not None:
            bounds.append(f"{'>' if lo_open else '>='} {lo:g}")
        if hi is not None:
            bounds.append(f"<= {hi:g}")
        return (
            "a finite number"
            + (" " + " and ".join(bounds) if bounds else "")
            + (" or null" if nullable else "")
        )

    return rule


def boolean(v) -> str | None:
    return None if isinstance(v, bool) else "true or false"


def one_of(*choices) -> Rule:
    def rule(v):
        return None if v in choices else "one of " + ", ".join(str(c) for c in choices)

    return rule


def device(v) -> str | None:
    if isinstance(v, str) and (v in ("cpu", "cuda", "auto") or re.fullmatch(r"cuda:\d+", v)):
        return None
    return "cpu, cuda, cuda:N or auto"


def split(v) -> str | None:
    allowed = "[train, val] or [train, val, test] fractions >= 0 that sum to 1, e.g. [0.6, 0.2, 0.2]"
    if not isinstance(v, (list, tuple, ListConfig)) or len(v) not in (2, 3):
        return allowed
    if not all(_is_num(x) and x >= 0 for x in v) or abs(sum(float(x) for x in v) - 1.0) > 1e-6 or v[0] <= 0:
        return allowed
    return None


def resume(v) -> str | None:
    if v is True or v is False or v == "auto":
        return None
    return "true (continue from the run directory's checkpoint), false, or auto (resume when there is one)"


def nonempty_str(v) -> str | None:
    return None if isinstance(v, str) and v.strip() else "a non-empty string"


def positive_list_or_null(v) -> str | None:
    if v is None:
        return None
    if isinstance(v, (list, tuple, ListConfig)) and len(v) > 0 and all(_is_num(x) and x > 0 for x in v):
        return None
    return "a non-empty list of numbers > 0 (e.g. [0.6, 1.0]) or null"


def str_or_null(v) -> str | None:
    return None if v is None or (isinstance(v, str) and v.strip()) else "a non-empty string or null"


def int_list(lo: int = 1) -> Rule:
    def rule(v):
        if isinstance(v, (list, tuple, ListConfig)) and len(v) > 0 and all(_is_int(x) and x >= lo for x in v):
            return None
        return f"a non-empty list of integers >= {lo}"

    return rule


TRAIN_RULES: dict[str, Rule] = {
    "seed": integer(),
    "data.path": nonempty_str,
    "data.split": split,
    "data.split_seed": integer(),
    "data.demos_per_map": integer(1, nullable=True),
    "data.max_maps": integer(1, nullable=True),
    "data.world_gamma": number(0.0, 1.0, lo_open=True, nullable=True),
    "data.augment": one_of("none", "flips", "d4"),
    "data.windows": integer(0, nullable=True),
    "data.incomplete": one_of("truncate", "drop", "error"),
    "data.max_array_gb": number(0.0, lo_open=True),
    "data.style": one_of(*STYLES),
    "driving.choice": one_of(*CHOICES),
    "driving.collision_cost": number(0.0),
    "driving.temperature": number(0.0, lo_open=True),
    "data.densities": positive_list_or_null,
    "model.hidden": integer(1),
    "model.depth": integer(0),
    "model.head_depth": integer(0),
    "model.dilations": int_list(1),
    "model.pointwise": integer(0),
    "model.context_dropout": lambda v: None if _is_num(v) and 0.0 <= v < 1.0 else "a number in [0, 1)",
    "model.n_outputs": integer(1),
    "model.output": one_of("free", "negative"),
    "model.cell": one_of("linear", "cell_mlp", "conv"),
    "model.init_weight": number(0.0, lo_open=True),
    "model.penalty_gain": number(0.0, lo_open=True),
    "optim.lr": number(0.0, lo_open=True),
    "optim.weight_decay": number(0.0),
    "trainer.algorithm": one_of("maxent", "apprenticeship"),
    "trainer.steps": integer(1),
    "trainer.batch_maps": integer(1),
    "trainer.eval_every": integer(0),
    "trainer.eval_paths": boolean,
    "trainer.eval_train": boolean,
    "trainer.eval_batch_maps": integer(1),
    "trainer.log_every": integer(0),
    "trainer.image_every": integer(0),
    "trainer.image_maps": integer(0),
    "trainer.checkpoint_every": integer(0),
    "trainer.resume": resume,
    "overwrite": boolean,
    "trainer.grad_clip": number(0.0, lo_open=True, nullable=True),
    "trainer.lr_schedule": one_of("constant", "cosine"),
    "trainer.lr_min_factor": number(0.0, 1.0),
    "trainer.warmup_steps": integer(0),
    "trainer.early_stop_patience": integer(0),
    "trainer.track_visitation": boolean,
    "trainer.diverge_factor": number(1.0, lo_open=True),
    "trainer.diverge_patience": integer(0),
    "trainer.select": one_of("last", "best"),
    "trainer.objective": one_of("visitation", "likelihood"),
    "trainer.reward_l2": number(0.0),
    "trainer.device": device,
    "trainer.threads": integer(1, nullable=True),
    "trainer.apprenticeship.policy": one_of("soft", "hard"),
    "trainer.apprenticeship.iterations": integer(1),
    "trainer.apprenticeship.tol": number(0.0, lo_open=True),
    "trainer.apprenticeship.reward_norm": number(0.0, lo_open=True),
    "trainer.success_tolerance": number(0.0),
    "logger.enabled": boolean,
}

EVAL_RULES: dict[str, Rule] = {
    "ckpt": nonempty_str,
    "split": one_of("train", "val", "test", "all"),
    "batch_maps": integer(1),
    "device": device,
    "driving.episodes": integer(0),
    "driving.seed": integer(0, nullable=True),
    "driving.env_id": str_or_null,
    "driving.density": number(0.0, lo_open=True, nullable=True),
    "driving.simulation_frequency": integer(1, nullable=True),
    "driving.max_steps": integer(1, nullable=True),
    "driving.lanes_count": integer(1, nullable=True),
    "driving.vehicles_count": integer(0, nullable=True),
    "driving.style": one_of(None, *STYLES),
    "driving.choice": one_of(None, *CHOICES),
    "driving.collision_cost": number(0.0, nullable=True),
    "driving.temperature": number(0.0, lo_open=True, nullable=True),
}


def check_config(cfg: DictConfig, rules: dict[str, Rule], command: str = "deep-irl-train") -> None:
    """Raise :class:`ConfigError` for the first key whose value breaks its rule (keys absent from
    ``cfg`` are skipped: a model without ``depth`` has no depth to check)."""
    for key, rule in rules.items():
        node = OmegaConf.select(cfg, key, default=_MISSING, throw_on_missing=False)
        if node is _MISSING:
            continue
        value = (
            OmegaConf.to_container(node, resolve=True) if isinstance(node, (DictConfig, ListConfig)) else node
        )
        allowed = rule(value)
        if allowed is not None:
            raise ConfigError(f"{command}: {SettingError(key, value, allowed)}")


_MISSING = object()


def check_data_choice(
    overrides: Sequence[str], choices: dict, conf_dir: str | Path, command: str = "deep-irl-train"
) -> None:
    """``data=X`` given without ``experiment=`` while a shipped ``experiment=X`` exists: the
    dataset's settings (planner, objective, model) live in that experiment, so say to use it."""
    given = {o.split("=", 1)[0].lstrip("+~") for o in overrides if "=" in o}
    data, experiment = choices.get("data"), choices.get("experiment")
    if "data" not in given or "experiment" in given or not data or data == experiment:
        return
    if (Path(conf_dir) / "experiment" / f"{data}.yaml").exists():
        raise ConfigError(
            f"{command}: data={data} selects only the dataset; its planner, objective and model settings are "
            f"in experiment={data}. Run `{command} experiment={data}` (or pass experiment=... explicitly to "
            f"train experiment {experiment!r}'s settings on this data)."
        )
