"""The one error type for a setting a library call refuses, below every layer.

A library function names its own argument (``horizon``, ``incomplete``); the app layer, which
knows where the value came from, names the config key instead (``planner.horizon``,
``data.incomplete``) by reading :attr:`SettingError.setting`.
"""

from __future__ import annotations


class SettingError(ValueError):
    """A setting's value is not allowed.

    Attributes:
        setting: the argument's name (e.g. ``"horizon"``).
        value: the value that was refused.
        allowed: what would be accepted, in words (``"an integer >= 1"``).
    """

    def __init__(self, setting: str, value: object, allowed: str, why: str = "") -> None:
        self.setting, self.value, self.allowed, self.why = setting, value, allowed, why
        super().__init__(self.describe(setting))

    def describe(self, name: str) -> str:
        """The message with the setting called ``name`` (a config key in the app layer)."""
        shown = _inline(self.value)
        text = f"{name}={shown} is not allowed: expected {self.allowed}"
        return f"{text} ({self.why})" if self.why else text


def _inline(value: object) -> str:
    """A value as one line: ``'abc'``, ``2.5``, ``[0.5, 0.5]``, ``null``, ``true``."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)
