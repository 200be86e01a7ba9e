"""Shared test settings: float64 by default in numerical checks, deterministic seeds."""

import os
import sys

import pytest
import torch
from hypothesis import settings

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True)
settings.load_profile("ci")


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
