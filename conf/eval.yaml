# deep-irl-eval: evaluate a checkpoint (a run directory or a .safetensors file) on a split.
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
ckpt: ???
split: test        # train | val | test (the run's own split) | all (every map of the dataset)
data_path: null    # evaluate on another dataset file with the same feature channels (relative to the current directory)
batch_maps: 32
device: cpu
out: null          # where to write the metrics JSON (default: <run dir>/eval_<split>.json)
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-eval
    header: |
      deep-irl-eval: evaluate a trained run on a split; drive TTC-lattice (highway) runs closed loop (docs/training.md).
        deep-irl-eval ckpt=runs/site split=test
driving:            # lattice (highway) runs: closed-loop driving in highway-env
  episodes: 50      # 0: skip
  seed: null        # episodes use seeds seed .. seed + episodes - 1; null: 100000.. (hidden: no
                    # shipped dataset was collected on them; deep_irl.envs.demos.EVAL_SEEDS_START)
  env_id: null      # highway-env id; null: the dataset's (meta.env_id), else highway-fast-v0
  density: null     # vehicles_density; null: the dataset's env_config (0.6 for the shipped files)
  simulation_frequency: null   # null: the dataset's env_config (15)
  lanes_count: null      # lanes of the road (highway-env's lanes_count); null: the dataset's env_config, else the env's (3 for highway-fast)
  vehicles_count: null   # other vehicles on the road (highway-env's vehicles_count); null: the dataset's env_config, else the env's (20 for highway-fast)
  max_steps: null   # cap on decisions per episode (null: the env's duration, 30 for highway-fast)
  choice: null      # how the learned reward's planner picks a root action: greedy | sample (the MaxEnt
                    # policy); null: the run's own driving.choice (experiment=highway_drivers: greedy), else greedy
  collision_cost: null   # fixed cost per step in a predicted collision node added to the learned reward; null:
                    # the run's own driving.collision_cost (experiment=highway_drivers: 10), else 0
  temperature: null  # with choice=sample: draw from the MaxEnt policy sharpened to p^(1/temperature); null: the
                    # run's own driving.temperature, else 1 (the policy itself)
  style: null       # the expert baseline: idm | aggressive | defensive | vi; null: the dataset's meta.style (else vi)
  baselines: [expert, bc, speed_risk, idle, random]   # also: caution (plan with -risk only). With expert: every policy's headway W1, lane-change gap and agreement to it; bc: behaviour cloning fitted on the run's training split
  record: true      # one episode of the learned policy as a TensorBoard video
