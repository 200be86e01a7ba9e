"""Fixtures of the fault suite: a finished tiny run (seconds) and private copies of it."""

import shutil

import pytest

from deep_irl.testing.faults import TINY_RUN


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
