"""The one failure wrapper of every deep-irl command: a user's mistake is one logged line and exit
code 2, a diverged run exit code 3, and anything else a traceback (a bug to report).

Library errors name their own arguments (``horizon``, ``incomplete``); where one carries the
arguments it names (``DatasetError.settings``), the message says which config keys set them.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from omegaconf import DictConfig

from deep_irl.app.config import ConfigError
from deep_irl.data import DatasetError
from deep_irl.errors import SettingError
from deep_irl.export.loader import FeatureMismatchError, ModelFileError, ModelOutputError
from deep_irl.export.onnx_model import ExportError
from deep_irl.files import DiskFullError
from deep_irl.io.bags import BagError
from deep_irl.mdp.primitives import PrimitiveError
from deep_irl.planning.checks import UnreachableGoalError
from deep_irl.training.checkpoint import CheckpointError
from deep_irl.training.loop import TrainingDiverged

EXIT_BAD_INPUT = 2  # a config value, the data, a checkpoint or the run directory: the message says which
EXIT_DIVERGED = 3  # the run diverged: the checkpoints on disk are the last good ones

#: errors that are the user's to fix (the message says how), never a traceback
USER_ERRORS: tuple[type[BaseException], ...] = (
    ConfigError,
    DatasetError,
    CheckpointError,
    ExportError,
    FeatureMismatchError,
    ModelOutputError,
    ModelFileError,
    UnreachableGoalError,
    DiskFullError,
    SettingError,
    PrimitiveError,
    BagError,
    FileNotFoundError,
)

#: library argument -> the config key that sets it
SETTING_KEYS = {
    "horizon": "planner.horizon",
    "reach_goal": "planner.reach_goal",
    "incomplete": "data.incomplete",
    "target_speeds": "data.target_speeds",
    "collisions": "data.collisions",
    "lane_changes": "data.lane_changes",
    "speed_labels": "data.speed_labels",
    "densities": "data.densities",
    "augment": "data.augment",
    "primitives": "data.primitives",
    "windows": "data.windows",
    "max_array_gb": "data.max_array_gb",
    "lr": "optim.lr",
    "grad_clip": "trainer.grad_clip",
    "diverge_factor": "trainer.diverge_factor",
    "diverge_patience": "trainer.diverge_patience",
}


def user_message(e: BaseException) -> str:
    """The error's message, with the config keys of the arguments it names."""
    text = str(e)
    keys = [SETTING_KEYS[s] for s in getattr(e, "settings", ()) if s in SETTING_KEYS]
    if keys:
        text += f" [config: {', '.join(keys)}]"
    return text


def fail(log: logging.Logger, e: BaseException, code: int = EXIT_BAD_INPUT) -> NoReturn:
    log.error("%s", user_message(e))
    sys.exit(code)


def run_command(fn: Callable[[DictConfig], Any], cfg: DictConfig, log: logging.Logger) -> Any:
    """``fn(cfg)``, with the failure rules of the module docstring."""
    try:
        return fn(cfg)
    except TrainingDiverged as e:
        fail(log, e, EXIT_DIVERGED)
    except USER_ERRORS as e:
        fail(log, e)
