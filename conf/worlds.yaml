# deep-irl-worlds: rebuild the benchmark datasets (the shipped ObjectWorld, BinaryWorld, navigation
# and car-lattice files; docs/worlds.md): the same seed gives the same arrays.
#   deep-irl-worlds out=data                              # all four, as shipped
#   deep-irl-worlds only=[car_lattice] out=data
#   deep-irl-worlds only=[navigation] navigation.terrains=50 seed=1 out=/tmp/data
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
only: [objectworld, binaryworld, navigation, car_lattice]   # which worlds: <out>/<world>.npz each
out: ???            # folder to write to (relative to the current directory)
seed: 0             # seed of every world
grid_worlds:        # ObjectWorld and BinaryWorld
  maps: 16
  size: 32          # map side in cells
  demos_per_map: 128
  demo_length: 8    # states per demonstration
navigation:
  terrains: 25
  size: 32
  goals_per_terrain: 4
  paths_per_goal: [1, 4]   # min, max
car_lattice:
  terrains: 20
  size: 24
  goals_per_terrain: 4
  paths_per_goal: [1, 3]
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-worlds
    header: |
      deep-irl-worlds: rebuild the benchmark datasets (ObjectWorld, BinaryWorld, navigation, car lattice) with their experts.
        deep-irl-worlds only=[navigation] out=data
