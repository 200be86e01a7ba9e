"""Shared test settings: float64 by default in numerical checks, deterministic seeds; the wheel
installed in a fresh virtual environment, once per session, for the slow install tests."""

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from hypothesis import settings

from deep_irl.testing.shell import sh

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))

if os.environ.get("PYTEST_XDIST_WORKER"):  # one torch thread per test worker (a worker per core)
    torch.set_num_threads(1)

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True)
settings.load_profile("ci")


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


@pytest.fixture(scope="session")
def installed(tmp_path_factory):
    """deep-irl built as a wheel and installed (no -e) into a fresh virtual environment:
    ``wheel`` (the file), ``venv``, ``bin`` (its scripts folder)."""
    root = tmp_path_factory.mktemp("install")
    repo = Path(__file__).resolve().parents[1]
    wheels = root / "wheels"
    sh([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", wheels, repo], cwd=root)
    (wheel,) = wheels.glob("deep_irl-*.whl")
    venv = root / "venv"
    sh([sys.executable, "-m", "venv", venv], cwd=root)
    sh([venv / "bin" / "pip", "install", "-q", wheel], cwd=root)
    return SimpleNamespace(wheel=wheel, venv=venv, bin=venv / "bin")
