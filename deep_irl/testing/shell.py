"""Running the installed commands from tests: one helper, imported (tests are not a package, so a
helper in a conftest.py is not importable by name from every test folder)."""

from __future__ import annotations

import subprocess


def sh(args, cwd, timeout: float = 900) -> str:
    """Run a command; fail with its output unless it exits 0. Returns its stdout."""
    res = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{args}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res.stdout
