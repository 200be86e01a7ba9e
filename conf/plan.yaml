# deep-irl-plan: a least-cost path on a cost map, or a car's path on a lattice export, printed and
# drawn (docs/nav2.md, docs/car_lattice.md). Paths are relative to the current directory.
#   deep-irl-plan costmap=runs/site/costmaps/site.yaml start=[21,26] goal=[3,9]
#   deep-irl-plan costmap=runs/site/costmaps/site.yaml world=true start=[1.2,3.5] goal=[4.0,0.25]
#   deep-irl-plan export=runs/car/export features=maps/site.yaml world=true start=[1.0,2.0,0.0] goal=[6.5,3.0]
#   deep-irl-plan export=runs/car/export features=pkg://datasets/car_lattice.npz path=78
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
costmap: null      # grid: a cost map (deep-irl-costmap's STEM.yaml or STEM.npy, or any map_server YAML)
export: null       # lattice: an export folder of a pose-lattice run (deep-irl-export of experiment=car_lattice)
features: null     # lattice: the map: a ROS map_server .yaml (features extracted as the model was trained) or a dataset .npz
map_index: 0       # lattice, with a dataset .npz: which map
path: null         # lattice, with a dataset .npz: plan the query of this demonstration (its map, start and goal), drawn beside it
start: null        # [row, col] (grid) or [heading index, row, col] (lattice); with world=true [x, y] (grid) or [x, y, yaw] (lattice)
goal: null         # [row, col]; with world=true [x, y] metres (a lattice goal is a cell, reached in any heading)
world: false       # start and goal in world metres (the map's resolution and origin convert them)
connectivity: 8    # grid: 4 or 8 (diagonals never cut corners)
expert: null       # grid: a recorded path to draw beside the plan: a CSV of world x,y metres or a .npy of (row, col) cells
background: null   # grid: a map_server YAML drawn on the left panel (default: the passable cells)
extra_layers: {}   # lattice, with a ROS map: this map's layer files, for models trained with extra layers
max_pixels: null   # lattice, with a ROS map: refuse images larger than this before decoding
out: null          # the figure (PNG); null: <costmap stem>_plan.png beside the cost map, or plans/<features>.png in the run
plot: true         # false: no figure
save_path: null    # write the planned path as .npy: (L, 2) cells (grid) or (L, 4) heading, row, col, action (lattice)
json: false        # print the result as one JSON line
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-plan
    header: |
      deep-irl-plan: a least-cost path on a cost map (costmap=) or a car's path on a lattice export (export=), printed and drawn.
        deep-irl-plan costmap=runs/site/costmaps/site.yaml start=[21,26] goal=[3,9]
