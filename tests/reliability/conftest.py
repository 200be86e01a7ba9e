"""Fixtures of the fault suite: a finished tiny run (seconds), private copies of it, and a tiny
exported model."""

import shutil

import pytest

from deep_irl.export.onnx_model import export_model
from deep_irl.rewards import CellMLP
from deep_irl.testing.faults import TINY_RUN, tiny_grid


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A finished tiny navigation run (4 steps, checkpoints at 2 and 4, best by validation NLL)."""
    from deep_irl.app.train import compose_config, run

    root = tmp_path_factory.mktemp("finished") / "run"
    run(compose_config(TINY_RUN), root)
    return root


@pytest.fixture
def run_copy(finished_run, tmp_path):
    """A private copy of the finished run (tests may resume, overwrite or damage it)."""
    dst = tmp_path / "run"
    shutil.copytree(finished_run, dst)
    return dst


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny model exported with its card (channels road, grass, dist)."""
    ds = tiny_grid()
    model = CellMLP(3, hidden=4, depth=1, output="negative")
    model.fit_normalization(ds.feature_tensor(), ds.mdp().state_mask)
    out = tmp_path_factory.mktemp("export")
    export_model(model, ds, out)
    return out
