# Expert demonstrations on highway-env's time-to-collision lattice (docs/highway.md).
# The config of the repository's own collection script (how the shipped highway.npz was made).
# To collect TTC-lattice data yourself: deep-irl-collect style=vi traffic=false (docs/highway.md).

env_id: highway-fast-v0
# highway-env config overrides (env.configure before the first reset). The expert's settings:
# keep in sync with deep_irl.envs.highway.EXPERT_ENV_CONFIG.
env_config:
  simulation_frequency: 15
  vehicles_density: 0.6
horizon_s: 10.0           # lattice prediction horizon [s] (finite_mdp's horizon)
time_quantization: null   # seconds per lattice step; null: 1 / policy_frequency (as to_finite_mdp)
max_steps: null           # cap on decisions per episode; null: the env's duration
episodes: 20
seed: 0                   # episode k is env.reset(seed=seed + k)
keep_crashed: false       # false: drop crashed episodes; true: keep them (extras.crashed flags them)
output: data/highway.npz  # relative to the current directory (the shipped file, from a checkout)

hydra:
  run:
    dir: outputs/collect_highway/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
