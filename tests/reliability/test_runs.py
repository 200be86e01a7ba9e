"""Runs are protected: the run directory's rules (resume, overwrite, config comparison, the lock,
stray temporaries). Every refusal leaves the files on disk as they were (hashes)."""

import json
import logging
import os
import socket
import subprocess
import sys
import time

import pytest
import torch
from safetensors.torch import load_file

from deep_irl.app.config import ConfigError
from deep_irl.app.rundir import LOCK_NAME, RunDirError, RunLock
from deep_irl.app.train import compose_config, run
from deep_irl.testing.faults import TINY_RUN, file_hashes, train_command
from deep_irl.training.checkpoint import read_metadata


def tiny(*overrides):
    return compose_config([*TINY_RUN, *overrides])


def test_resume_true_into_a_mistyped_directory_is_an_error(tmp_path):
    with pytest.raises(RunDirError, match="no checkpoint to resume") as e:
        run(tiny("trainer.resume=true"), tmp_path / "typo")
    assert str(tmp_path / "typo" / "checkpoints" / "last.safetensors") in str(e.value)
    assert "trainer.resume=auto" in str(e.value)
    assert not (tmp_path / "typo" / "checkpoints").exists()


def test_resume_auto_starts_fresh_then_resumes(tmp_path):
    res = run(tiny("trainer.resume=auto", "trainer.steps=2"), tmp_path / "r")
    assert res.metrics["steps"] == 2
    res = run(tiny("trainer.resume=auto", "trainer.steps=4"), tmp_path / "r")
    assert res.metrics["steps"] == 4 and res.history[0]["step"] == 1  # history carried over


@pytest.mark.parametrize("extra", [[], ["trainer.steps=8"]])
def test_a_finished_run_is_refused_without_resume_or_overwrite(run_copy, extra):
    before = file_hashes(run_copy)
    with pytest.raises(RunDirError, match="holds a finished run at step 4 of 4") as e:
        run(tiny(*extra), run_copy)
    assert (
        str(run_copy) in str(e.value)
        and "trainer.resume=true" in str(e.value)
        and "overwrite=true" in str(e.value)
    )
    assert file_hashes(run_copy) == before


def test_overwrite_replaces_the_previous_run(run_copy):
    (run_copy / "export").mkdir()
    old = read_metadata(run_copy / "checkpoints" / "last.safetensors")
    res = run(tiny("overwrite=true", "trainer.steps=2", "trainer.checkpoint_every=1"), run_copy)
    new = read_metadata(run_copy / "checkpoints" / "last.safetensors")
    assert old["step"] == 4 and new["step"] == 2 and res.metrics["steps"] == 2
    assert json.loads((run_copy / "metrics.json").read_text())["metrics"]["steps"] == 2
    assert (run_copy / "export").exists()  # derived outputs are left (with a warning), not deleted


def test_resume_and_overwrite_together_are_refused(run_copy):
    before = file_hashes(run_copy)
    with pytest.raises(ConfigError, match="contradict"):
        run(tiny("trainer.resume=true", "overwrite=true"), run_copy)
    assert file_hashes(run_copy) == before


@pytest.mark.parametrize(
    "override,key",
    [
        ("data.split_seed=1", "data.split_seed"),  # would turn test maps into training maps
        ("data.split=[0.5,0.25,0.25]", "data.split"),
        ("data.max_maps=10", "data.max_maps"),
        ("data.incomplete=drop", "data.incomplete"),
        ("seed=1", "seed"),
        ("model.hidden=8", "model.hidden"),
        ("planner.horizon_factor=2.0", "planner.horizon_factor"),
        ("planner.reach_goal=false", "planner.reach_goal"),
        ("trainer.objective=likelihood", "trainer.objective"),
        ("trainer.batch_maps=2", "trainer.batch_maps"),
        ("optim.weight_decay=0.1", "optim.weight_decay"),
    ],
)
def test_resume_refuses_a_change_to_the_experiment(run_copy, override, key):
    before = file_hashes(run_copy)
    with pytest.raises(RunDirError, match="cannot resume") as e:
        run(tiny("trainer.resume=true", override), run_copy)
    msg = str(e.value)
    assert f"{key}: " in msg and "last.safetensors" in msg
    assert file_hashes(run_copy) == before


@pytest.mark.parametrize(
    "override",
    ["trainer.steps=5", "trainer.log_every=2", "trainer.eval_every=0", "trainer.checkpoint_every=1"],
)
def test_resume_allows_the_documented_changes(run_copy, override):
    res = run(tiny("trainer.resume=true", override), run_copy)
    assert res.metrics["steps"] == (5 if override == "trainer.steps=5" else 4)


def test_a_changed_learning_rate_is_applied_on_resume(run_copy):
    run(tiny("trainer.resume=true", "trainer.steps=5", "optim.lr=0.001"), run_copy)
    meta = read_metadata(run_copy / "checkpoints" / "last.safetensors")
    assert meta["step"] == 5
    assert [g["lr"] for g in meta["optimizer"]["param_groups"]] == [0.001]


def test_resume_with_validation_and_best_stays_bit_identical(tmp_path):
    # A constant learning rate: the preset's cosine schedule is a function of trainer.steps, which
    # the first half below changes (3 of 6), so its first steps would differ by design.
    common = [
        "experiment=objectworld",
        *TINY_RUN,
        "trainer.steps=6",
        "trainer.checkpoint_every=3",
        "trainer.lr_schedule=constant",
    ]
    run(compose_config([*common, "trainer.eval_every=3"]), tmp_path / "full")
    run(compose_config([*common, "trainer.eval_every=3", "trainer.steps=3"]), tmp_path / "part")
    run(compose_config([*common, "trainer.eval_every=3", "trainer.resume=true"]), tmp_path / "part")
    for name in ("last", "best"):
        a = load_file(str(tmp_path / "full" / "checkpoints" / f"{name}.safetensors"))
        b = load_file(str(tmp_path / "part" / "checkpoints" / f"{name}.safetensors"))
        assert all(torch.equal(a[k], b[k]) for k in a if k.startswith(("model.", "optim."))), name


def test_stray_temporaries_of_a_killed_save_are_removed(run_copy):
    stray = [
        run_copy / "checkpoints" / ".last.safetensors.abc123.tmp",
        run_copy / "checkpoints" / ".best.safetensors.x.tmp",
        run_copy / ".metrics.json.y.tmp",
    ]
    for p in stray:
        p.write_bytes(b"half a file")
    keep = run_copy / "checkpoints" / "notes.tmp"  # not a temporary of deep-irl's
    keep.write_text("mine")
    run(tiny("trainer.resume=true"), run_copy)
    assert not any(p.exists() for p in stray) and keep.read_text() == "mine"


# ---------------------------------------------------------------------- the lock
def write_lock(run_dir, **holder):
    run_dir.mkdir(parents=True, exist_ok=True)
    doc = {"pid": os.getpid(), "host": socket.gethostname(), "started": "then", "command": "test"}
    doc.update(holder)
    (run_dir / LOCK_NAME).write_text(json.dumps(doc))


def test_a_live_lock_keeps_a_second_run_out(run_copy):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        write_lock(run_copy, pid=sleeper.pid)
        before = file_hashes(run_copy)
        with pytest.raises(RunDirError, match=f"a run is in progress there \\(pid {sleeper.pid}"):
            run(tiny("trainer.resume=true"), run_copy)
        assert file_hashes(run_copy) == before
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_lock_from_another_host_is_refused_with_the_way_out(run_copy):
    write_lock(run_copy, host="elsewhere.example")
    with pytest.raises(RunDirError, match="on host elsewhere.example") as e:
        run(tiny("trainer.resume=true"), run_copy)
    assert f"delete {run_copy / LOCK_NAME}" in str(e.value)


@pytest.mark.parametrize("case", ["dead pid", "reused pid", "unreadable, old"])
def test_a_stale_lock_is_taken_over(run_copy, case):
    if case == "dead pid":
        p = subprocess.Popen([sys.executable, "-c", "pass"])
        p.wait()
        write_lock(run_copy, pid=p.pid)
    elif case == "reused pid":
        write_lock(run_copy, pid=os.getpid(), start="1")  # our pid, but another process's start time
    else:
        (run_copy / LOCK_NAME).write_text("{")
        old = time.time() - 3600
        os.utime(run_copy / LOCK_NAME, (old, old))
    res = run(tiny("trainer.resume=true"), run_copy)
    assert res.metrics["steps"] == 4 and not (run_copy / LOCK_NAME).exists()


def test_the_lock_is_released_after_a_failed_run(tmp_path):
    from deep_irl.data import DatasetError

    with pytest.raises(DatasetError, match="no such file"):
        run(tiny(f"data.path={tmp_path / 'missing.npz'}"), tmp_path / "r")
    assert not (tmp_path / "r" / LOCK_NAME).exists()
    with RunLock(tmp_path / "r") as lock:
        assert lock.held and json.loads((tmp_path / "r" / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (tmp_path / "r" / LOCK_NAME).exists()


def test_kill_9_leaves_a_stale_lock_that_the_next_run_takes_over(tmp_path, caplog):
    """A run killed with SIGKILL cannot remove its lock; while it lives a second run is refused
    (exit 2); once it is dead the next run detects the stale lock and resumes."""
    run_dir = tmp_path / "run"
    first = subprocess.Popen(
        train_command(
            *TINY_RUN, f"hydra.run.dir={run_dir}", "trainer.steps=100000", "trainer.checkpoint_every=1"
        ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        last = run_dir / "checkpoints" / "last.safetensors"
        deadline = time.time() + 120
        while not last.exists() and time.time() < deadline and first.poll() is None:
            time.sleep(0.2)
        assert last.exists(), "the first run never wrote a checkpoint"
        holder = json.loads((run_dir / LOCK_NAME).read_text())
        assert holder["pid"] == first.pid and holder["host"] == socket.gethostname()

        second = subprocess.run(
            train_command(*TINY_RUN, f"hydra.run.dir={run_dir}", "trainer.resume=auto"),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert second.returncode == 2, second.stdout[-2000:]
        assert f"a run is in progress there (pid {first.pid}" in second.stdout
    finally:
        first.kill()  # SIGKILL: no cleanup runs
        first.wait()
    assert (run_dir / LOCK_NAME).exists()  # left behind by the killed run
    step = read_metadata(run_dir / "checkpoints" / "last.safetensors")["step"]
    before = file_hashes(run_dir / "checkpoints")

    with caplog.at_level(logging.WARNING, logger="deep_irl"):
        res = run(tiny("trainer.resume=auto", f"trainer.steps={step}"), run_dir)  # the next run, in-process
    assert res.metrics["steps"] == step
    assert "removing a stale lock" in caplog.text and f"pid {first.pid}" in caplog.text
    assert not (run_dir / LOCK_NAME).exists()
    after = file_hashes(run_dir / "checkpoints")
    assert after["last.safetensors"] == before["last.safetensors"]  # no step left to run: unchanged


def test_a_checkpoint_written_before_the_newer_keys_still_resumes(run_copy):
    """Checkpoints of older deep-irl versions lack data.incomplete, data.max_array_gb and
    overwrite; they ran as the defaults do, so resuming them is no change of experiment."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    path = run_copy / "checkpoints" / "last.safetensors"
    with safe_open(str(path), framework="pt") as f:
        meta = json.loads(f.metadata()["deep_irl"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    for key in ("incomplete", "max_array_gb"):
        del meta["config"]["data"][key]
    del meta["config"]["overwrite"]
    save_file(tensors, str(path), metadata={"deep_irl": json.dumps(meta)})
    assert run(tiny("trainer.resume=true", "trainer.steps=5"), run_copy).metrics["steps"] == 5
    with pytest.raises(RunDirError, match='data.incomplete: "truncate" -> "drop"'):
        run(tiny("trainer.resume=true", "data.incomplete=drop"), run_copy)


def test_a_requeued_slurm_job_takes_over_its_own_lock_from_another_node(run_copy, monkeypatch):
    write_lock(run_copy, host="node17", pid=4242, slurm_job="987654")
    monkeypatch.setenv("SLURM_JOB_ID", "987654")
    assert run(tiny("trainer.resume=auto"), run_copy).metrics["steps"] == 4
    write_lock(run_copy, host="node17", pid=4242, slurm_job="111")  # another job: not ours to break
    with pytest.raises(RunDirError, match="on host node17"):
        run(tiny("trainer.resume=auto"), run_copy)


def test_a_refused_command_leaves_even_hydras_record_untouched(run_copy):
    """Hydra writes DIR/.hydra/ and appends to DIR/train.log before a run can look: the command
    checks the run directory before Hydra starts, so a refused one changes no file there."""
    (run_copy / ".hydra").mkdir()
    (run_copy / ".hydra" / "overrides.yaml").write_text("- debug=fast\n")
    (run_copy / "train.log").write_text("the finished run's log\n")
    before = file_hashes(run_copy)
    for extra in ([], ["trainer.resume=true", "seed=3"]):
        out = subprocess.run(
            train_command(*TINY_RUN, f"hydra.run.dir={run_copy}", *extra),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 2, out.stdout[-2000:] + out.stderr[-2000:]
        assert str(run_copy) in out.stdout and (
            "holds a finished run" in out.stdout or "seed: 0 -> 3" in out.stdout
        )
    assert file_hashes(run_copy) == before
