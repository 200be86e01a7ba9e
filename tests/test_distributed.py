"""Data-parallel training: a 2-process torchrun (gloo) run gives the same parameters as one
process on the same data, and only rank 0 writes logs and checkpoints."""

import os
import subprocess
import sys

import torch
from safetensors.torch import load_file

COMMON = [
    "experiment=objectworld",
    "debug=fast",
    "trainer.steps=4",
    "trainer.batch_maps=4",
    "trainer.eval_every=0",
    "trainer.image_every=0",
    "trainer.threads=1",
    "trainer.eval_train=false",
    "trainer.objective=visitation",
]


def _run(args, run_dir, tmp_path, nproc=None):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    launcher = [sys.executable, "-m"]
    if nproc:
        launcher += ["torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}", "-m"]
    cmd = launcher + [
        "deep_irl.app.train",
        *args,
        f"hydra.run.dir={run_dir}",  # one run directory, given once
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    return res


def test_two_process_gloo_run_matches_one_process(tmp_path):
    _run(COMMON, tmp_path / "single", tmp_path)
    _run(COMMON, tmp_path / "ddp", tmp_path, nproc=2)
    a = load_file(str(tmp_path / "single" / "checkpoints" / "last.safetensors"))
    b = load_file(str(tmp_path / "ddp" / "checkpoints" / "last.safetensors"))
    keys = [k for k in a if k.startswith("model.")]
    assert keys and set(keys) <= set(b)
    for k in keys:
        assert torch.allclose(a[k], b[k], atol=1e-5, rtol=1e-4), k
    # rank 0 alone logged: one TensorBoard event file, one metrics.json, one checkpoint
    assert len(list((tmp_path / "ddp" / "tb").glob("events.out.tfevents.*"))) == 1
    assert (tmp_path / "ddp" / "metrics.json").exists()
    assert sorted(p.name for p in (tmp_path / "ddp" / "checkpoints").iterdir()) == ["last.safetensors"]


def test_distributed_needs_an_explicit_run_dir(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        "-m",
        "deep_irl.app.train",
        *COMMON,
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert res.returncode != 0 and "pass hydra.run.dir" in res.stdout + res.stderr
