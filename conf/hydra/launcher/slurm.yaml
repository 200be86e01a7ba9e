# Slurm through submitit (hydra-submitit-launcher, the `sweeps` extra). docs/training.md (Sweeps).
#   deep-irl-train -m seed=0,1,2 hydra/launcher=slurm hydra.launcher.partition=cpu
#   deep-irl-train hparams_search=navigation_optuna hydra/launcher=slurm hydra.sweeper.n_jobs=16
# Every multirun becomes one Slurm job array (one task per Hydra job), submitted from the
# machine where the command runs (a login node). That process waits for the array, then writes
# the sweep summary: run it inside tmux / screen, or rebuild the summary later with
# `python -m deep_irl.training.sweeps <sweep dir>`. The jobs run the same Python interpreter
# (sys.executable) on a shared filesystem: the project and its virtual environment must be
# visible from the compute nodes at the same path.
# Fields set to null are left out of the sbatch script (the cluster's defaults apply).
# A GPU run: hydra.launcher.gpus_per_node=1 trainer.device=cuda.
defaults:
  - submitit_slurm
  - _self_

# --- where submitit keeps each job's sbatch script, pickled task, result and stdout / stderr
# logs (%j: the Slurm job id, <array id>_<task>). Inside the sweep directory, next to the runs.
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
# --- sbatch --job-name
name: ${hydra.job.name}
# --- sbatch --partition: the queue; null: the cluster's default partition
partition: null
# --- sbatch --qos / --account: quality of service and the account billed (null: your defaults)
qos: null
account: null
# --- sbatch --time, in minutes: Slurm stops a job that runs longer. The default navigation
# run trains in about 30 s on 2 cores (docs/training.md); larger data and models need more.
# See max_num_timeout.
timeout_min: 60
# --- sbatch --cpus-per-task: CPU cores of each job. Let torch use exactly these:
# 'trainer.threads=${hydra:launcher.cpus_per_task}' on the command line.
cpus_per_task: 4
# --- sbatch --gpus-per-node: GPUs of each job; null: none requested (the trainer defaults to
# trainer.device=cpu). 1 with trainer.device=cuda for a GPU run.
gpus_per_node: null
# --- sbatch --ntasks-per-node / --nodes: one process on one node per Hydra job (the trainer is
# a single process; data-parallel training over several tasks is configured separately).
tasks_per_node: 1
nodes: 1
# --- sbatch --mem, in GB per node; null: the partition's default memory per CPU applies.
mem_gb: 8
# --- sbatch --constraint (node features, e.g. "v100") and --gres (e.g. "gpu:a100:1"; use
# either gres or gpus_per_node); --exclude: nodes to avoid ("node[01-03]").
constraint: null
gres: null
exclude: null
# --- sbatch --comment
comment: null
# --- sbatch --array ...%N: at most this many tasks of the array run at once (a fair-share cap).
array_parallelism: 32
# --- Requeue on timeout: Slurm signals the job signal_delay_s seconds before its time limit;
# submitit then requeues it, at most max_num_timeout times. The requeued task reruns in the
# same job directory: add trainer.resume=auto so it continues from checkpoints/last.safetensors
# (written every trainer.checkpoint_every steps) instead of starting over (the first run starts
# fresh; the run lock of the killed incarnation is recognised by its SLURM_JOB_ID). 0: never requeue.
signal_delay_s: 120
max_num_timeout: 0
# --- Shell lines run in the sbatch script before the job starts, e.g.
#   ["module load cuda/12.4", "export OMP_NUM_THREADS=4"]
setup: null
# --- Any other sbatch option, without the leading "--", e.g. {mail-type: END, mail-user: me@lab}
additional_parameters: {}
# --- false: separate *_log.out and *_log.err files per job in submitit_folder; true: one file.
stderr_to_stdout: false
