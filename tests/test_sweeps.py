"""Sweeps: multiruns through the joblib and submitit launchers and the Optuna sweeper complete and
leave summary.md / summary.json in their sweep directory; summarize_sweep rebuilds them after the
fact. The launcher and sweeper plugins come with the `sweeps` extra (pip install -e '.[sweeps]');
without them these tests are skipped."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from deep_irl.app.common import CONF_DIR
from deep_irl.app.sweeps import guess_direction, main, summarize_sweep

FAST = ["debug=fast", "trainer.threads=1", "logger.enabled=false"]
PRESETS = sorted(f[:-5] for f in os.listdir(os.path.join(CONF_DIR, "hparams_search")) if f.endswith(".yaml"))


def needs(plugin: str):
    """Skip unless a Hydra plugin of the `sweeps` extra is installed."""
    try:
        found = importlib.util.find_spec(f"hydra_plugins.{plugin}") is not None
    except ModuleNotFoundError:  # no Hydra plugin at all
        found = False
    return pytest.mark.skipif(not found, reason=f"{plugin} missing: pip install -e '.[sweeps]'")


def multirun(tmp_path: Path, *overrides: str, env: dict | None = None) -> Path:
    """Run ``deep-irl-train -m`` in a subprocess; returns the (only) sweep directory."""
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "deep_irl.app.train",
            "-m",
            *FAST,
            *overrides,
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=240,
        env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})},
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    (sweep,) = [p.parent for p in (tmp_path / "outputs" / "multirun").rglob("summary.json")]
    return sweep


def compose_hydra(*overrides: str):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="train", overrides=list(overrides), return_hydra_config=True)
    GlobalHydra.instance().clear()
    return cfg


def check_summary(sweep: Path, n_jobs: int) -> dict:
    summary = json.loads((sweep / "summary.json").read_text())
    assert summary["n_jobs"] == n_jobs and summary["n_completed"] == n_jobs
    assert sorted(j["job"] for j in summary["jobs"]) == list(range(n_jobs))
    for j in summary["jobs"]:
        assert j["status"] == "completed" and isinstance(j["metrics"]["val/nll"], float)
        assert (sweep / j["dir"] / "metrics.json").exists() and (sweep / j["dir"] / "config.yaml").exists()
    table = (sweep / "summary.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| ") and "completed" in line]
    assert len(rows) == n_jobs and "val/nll" in table and "test/nll" in table
    return summary


# ---------------------------------------------------------------------- launchers and sweeper
@needs("hydra_joblib_launcher")
def test_joblib_multirun_writes_its_summary(tmp_path):
    sweep = multirun(
        tmp_path, "seed=0,1", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "optimized_metric=val/nll"
    )
    summary = check_summary(sweep, 2)
    assert summary["swept"] == ["seed"] and summary["launcher"].endswith("JoblibLauncher")
    assert {j["params"]["seed"] for j in summary["jobs"]} == {"0", "1"}
    assert summary["optimized_metric"] == "val/nll" and summary["direction"] == "minimize"
    values = {j["job"]: j["metrics"]["val/nll"] for j in summary["jobs"]}
    assert summary["best"]["value"] == min(values.values())
    assert "| seed |" in (sweep / "summary.md").read_text()


@needs("hydra_optuna_sweeper")
def test_optuna_search_completes_and_is_summarised(tmp_path):
    sweep = multirun(tmp_path, "hparams_search=objectworld_optuna", "hydra.sweeper.n_trials=2")
    summary = check_summary(sweep, 2)
    assert summary["sweeper"].endswith("OptunaSweeper")
    assert summary["optimized_metric"] == "val/nll" and summary["direction"] == "minimize"
    assert {"optim.lr", "optim.weight_decay", "model.hidden"} <= set(summary["swept"])
    # the sweeper's own best trial is the summary's best job
    assert summary["optuna"]["best_value"] == pytest.approx(summary["best"]["value"])
    assert float(summary["best"]["params"]["optim.lr"]) == pytest.approx(
        summary["optuna"]["best_params"]["optim.lr"]
    )


@needs("hydra_submitit_launcher")
def test_submitit_local_runs_a_job(tmp_path):
    sweep = multirun(
        tmp_path,
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=5",
        "hydra.launcher.cpus_per_task=1",
        "trainer.threads=${hydra:launcher.cpus_per_task}",
    )
    summary = check_summary(sweep, 1)
    assert (sweep / ".submitit").is_dir() and summary["jobs"][0]["job_id"]
    assert "job id" in (sweep / "summary.md").read_text()


# A stand-in for Slurm, enough for submitit's SlurmExecutor: sbatch checks the script, then runs the
# array's tasks one after another in the background; sacct reports their states; srun sends the
# output to submitit's log files.
FAKE_SLURM = {
    "sbatch": """
        import os, re, shutil, subprocess, sys
        from pathlib import Path
        state = Path(os.environ["FAKE_SLURM_STATE"])
        if sys.argv[1] == "--run":  # the "cluster": this array's tasks, one after another
            jid, script, first, last = sys.argv[2:]
            for t in range(int(first), int(last) + 1):
                (state / f"{jid}_{t}").write_text("RUNNING")
                env = dict(os.environ, SLURM_JOB_ID=jid, SLURM_ARRAY_JOB_ID=jid, SLURM_ARRAY_TASK_ID=str(t),
                           SLURM_NTASKS="1", SLURM_JOB_NUM_NODES="1", SLURM_NODEID="0",
                           SLURM_JOB_NODELIST="localhost", SLURM_PROCID="0", SLURM_LOCALID="0")
                rc = subprocess.run(["bash", script], env=env, timeout=200).returncode
                (state / f"{jid}_{t}").write_text("COMPLETED" if rc == 0 else "FAILED")
            sys.exit(0)
        state.mkdir(exist_ok=True)
        text = Path(sys.argv[-1]).read_text()
        m = re.search(r"#SBATCH --array=(\\d+)-(\\d+)", text)
        assert m and "#SBATCH --cpus-per-task=1" in text and "#SBATCH --partition=debug" in text, text
        jid = str(1000 + len(list(state.glob("*.sh"))))
        script = shutil.copy(sys.argv[-1], state / f"{jid}.sh")
        for t in range(int(m.group(1)), int(m.group(2)) + 1):
            (state / f"{jid}_{t}").write_text("PENDING")
        subprocess.Popen([sys.executable, __file__, "--run", jid, str(script), m.group(1), m.group(2)],
                         start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        print(f"Submitted batch job {jid}")
    """,
    "sacct": """
        import os, sys
        from pathlib import Path
        ids = [sys.argv[i + 1] for i, a in enumerate(sys.argv) if a == "-j"]
        print("JobID|State|NodeList")
        for f in sorted(Path(os.environ["FAKE_SLURM_STATE"]).glob("*_*")):
            if f.name.split("_")[0] in ids:
                print(f"{f.name}|{f.read_text()}|localhost")
    """,
    "srun": """
        import os, sys
        args, logs = sys.argv[1:], {}
        while args[0].startswith("--"):
            flag = args.pop(0)
            if flag in ("--output", "--error"):
                logs[flag] = args.pop(0)
        e = os.environ
        for flag, fd in (("--output", 1), ("--error", 2)):
            path = logs[flag].replace("%A", e["SLURM_ARRAY_JOB_ID"]).replace("%a", e["SLURM_ARRAY_TASK_ID"])
            path = path.replace("%j", e["SLURM_JOB_ID"]).replace("%t", "0")
            os.makedirs(os.path.dirname(path), exist_ok=True)
            os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND), fd)
        os.execv(args[0], args)
    """,
    "scancel": "",
}


@needs("hydra_submitit_launcher")
def test_slurm_launcher_config_against_a_stand_in_slurm(tmp_path):
    cfg = compose_hydra("hydra/launcher=slurm")
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert launcher.cpus_per_task == 4 and launcher.array_parallelism == 32 and launcher.timeout_min == 60

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in FAKE_SLURM.items():
        (bin_dir / f"{name}.py").write_text(textwrap.dedent(body))
        exe = bin_dir / name
        exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{bin_dir / name}.py" "$@"\n')
        exe.chmod(0o755)
    env = {"PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "FAKE_SLURM_STATE": str(tmp_path / "state")}
    sweep = multirun(
        tmp_path,
        "seed=0,1",
        "hydra/launcher=slurm",
        "hydra.launcher.partition=debug",
        "hydra.launcher.cpus_per_task=1",
        env=env,
    )
    summary = check_summary(sweep, 2)
    assert sorted(j["job_id"] for j in summary["jobs"]) == ["1000_0", "1000_1"]


# ---------------------------------------------------------------------- configs
@needs("hydra_optuna_sweeper")
@pytest.mark.parametrize("preset", PRESETS)
def test_hparams_search_presets_compose(preset):
    # the world_* presets serve whichever world preset the command names
    extra = {
        "world_optuna": ["experiment=binaryworld_conv"],
        "world_conv_optuna": ["experiment=binaryworld_conv"],
        "world_linear_optuna": ["experiment=binaryworld", "model=linear"],
    }.get(preset, [])
    cfg = compose_hydra(f"hparams_search={preset}", *extra)
    sweeper = cfg.hydra.sweeper
    assert sweeper._target_.endswith("OptunaSweeper") and sweeper.n_trials >= 10
    assert cfg.optimized_metric.startswith("val/"), "select on the validation maps, report test"
    assert sweeper.direction == guess_direction(cfg.optimized_metric)
    assert preset.startswith(cfg.experiment_name) or (
        extra and extra[0] == f"experiment={cfg.experiment_name}"
    )
    for key in sweeper.params:  # every searched key exists in the composed config
        assert OmegaConf.select(cfg, key, default=KeyError) is not KeyError, key


def test_hparams_search_is_optional_in_the_defaults():
    cfg = compose_hydra()
    assert cfg.hydra.sweeper._target_.endswith("BasicSweeper")
    assert "sweep_summary" in cfg.hydra.callbacks


# ---------------------------------------------------------------------- summarize_sweep on its own
def fake_job(sweep: Path, num: int, overrides: list[str], metrics: dict | None) -> None:
    job = sweep / str(num)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    (job / ".hydra" / "config.yaml").write_text("optimized_metric: test/success_rate\n")
    (job / ".hydra" / "hydra.yaml").write_text(f"hydra:\n  job:\n    num: {num}\n    id: job{num}\n")
    if metrics is not None:
        (job / "metrics.json").write_text(json.dumps({"metrics": metrics, "history": []}))


def test_summarize_sweep_after_the_fact(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    fake_job(
        sweep, 0, ["optim.lr=0.01", "debug=fast"], {"test/success_rate": 0.5, "val/nll": 3.0, "steps": 4}
    )
    fake_job(
        sweep, 1, ["optim.lr=0.1", "debug=fast"], {"test/success_rate": 0.75, "val/nll": 2.0, "steps": 4}
    )
    fake_job(sweep, 2, ["optim.lr=1.0", "debug=fast"], None)  # failed, or still running
    (sweep / ".submitit" / "123").mkdir(parents=True)  # never a job

    summary = summarize_sweep(sweep, write=False)
    assert not (sweep / "summary.json").exists()
    assert summary["n_jobs"] == 3 and summary["n_completed"] == 2
    assert [j["status"] for j in summary["jobs"]] == ["completed", "completed", "missing"]
    assert summary["swept"] == ["optim.lr"] and summary["common_overrides"] == {"debug": "fast"}
    # optimized_metric as the jobs saved it; a success rate is maximised
    assert summary["optimized_metric"] == "test/success_rate" and summary["direction"] == "maximize"
    assert summary["best"]["job"] == 1
    assert summary["columns"][:1] == ["test/success_rate"] and "steps" not in summary["columns"]

    assert summarize_sweep(sweep, metric="val/nll", write=False)["best"]["job"] == 1
    assert summarize_sweep(sweep, metric="val/nll", direction="maximize", write=False)["best"]["job"] == 0

    assert main([str(sweep), "--columns", "val/nll"]) == 0
    printed = capsys.readouterr().out
    assert "| job | optim.lr | status | val/nll |" in printed and "| 1 * | 0.1 | completed | 2 |" in printed
    assert "| 2 | 1.0 | missing |" in printed
    assert json.loads((sweep / "summary.json").read_text())["columns"] == ["val/nll"]
    assert (sweep / "summary.md").read_text() in printed

    with pytest.raises(FileNotFoundError):
        summarize_sweep(tmp_path / "nowhere")
