# deep-irl-data: a validated dataset from a robot's own files: its map_server map and its recorded
# drives (CSV files, ROS 1 / ROS 2 bags), for the grid or, with a primitive file, for a car's pose
# lattice (docs/nav2.md). Paths are relative to the current directory.
#   deep-irl-data map=maps/site.yaml recordings=[drives/] out=data/site.npz
#   deep-irl-data map=maps/site.yaml recordings=[drives/*.bag] primitives=output.json out=data/site_car.npz
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
map: ???                 # the map_server YAML of the map the robot drove on
recordings: ???          # a list: CSV files (x, y metres [, yaw rad] [, t]), ROS 1 .bag files, ROS 2 bag folders, folders of them, globs
out: ???                 # the dataset file (.npz), written atomically
primitives: null         # a Nav2-format primitive file (Nav2's own or deep-irl-primitives'): a pose-lattice dataset; null: a grid dataset
topic: null              # bags: the pose topic (nav_msgs/Odometry or geometry_msgs/PoseStamped); null: the bag's only one
transform: [0.0, 0.0, 0.0]   # x, y (m), yaw (rad) of the recording frame (e.g. odom) in the map frame, for every recording
columns: null            # CSV files without a header: their columns, e.g. [t, x, y] (default x, y or x, y, t)
goal: last               # last: each recording's last cell is its goal (one map entry per recording); grid only: shared | none
invalid: error           # a recording that cannot be used (off the map, through a wall, not drivable within the tolerance): error | drop (left out, reported)
tolerance_m: null        # pose lattice: the largest snapping error in metres (modified Hausdorff distance); null: two cells
connectivity: 8          # grid: 4 or 8 (diagonals never cut corners)
# How the map's features are made (deep-irl-export records them; deep-irl-costmap extracts a map the same way):
distance_clip: null      # clip obstacle distances (metres); null: no clip
unknown_passable: false  # unknown cells (-1) passable?
lethal_threshold: 100    # occupancy values >= this are impassable
occupancy_channel: false # add the occupancy channel
extra_layers: {}         # name -> a raster layer of the map's size (image or .npy): +extra_layers.grass=maps/grass.png
max_pixels: null         # refuse map images larger than this before decoding (null: PIL's limit)
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-data
    header: |
      deep-irl-data: a validated dataset from a robot's map and its recordings (CSV, ROS 1 / ROS 2 bags), grid or pose lattice.
        deep-irl-data map=maps/site.yaml recordings=[drives/] out=data/site.npz
