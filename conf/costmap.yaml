# deep-irl-costmap: map features -> a cost map with an exported model (docs/nav2.md).
# Paths are relative to the current directory; pkg://datasets/<name>.npz names a shipped dataset.
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
export: ???        # an export folder (reward.onnx) or the .onnx file (deep-irl-export)
features: ???      # a ROS map_server .yaml, a deep-irl dataset .npz (with map_index) or a (C, H, W) .npy
map_index: 0       # which map of a dataset
passable: null     # with a .npy: an (H, W) bool .npy (default: all passable)
resolution: null   # with a .npy: metres per cell (default 1)
origin: null       # with a .npy: [x, y] of the lower-left corner (default [0, 0])
feature_names: null  # with a .npy: its channel names in order (checked against the model card)
strict: true       # with a .npy and no feature_names: refuse (false: trust that its channels are in the card's order)
max_pixels: null   # ROS map images: refuse images larger than this before decoding (null: PIL's limit, 89478485)
# With a ROS map: how features are extracted. null takes the model card's setting (what training
# used: deep-irl-export records it), so leave them unset unless you know better.
distance_clip: null      # clip obstacle distances (metres)
unknown_passable: null   # unknown cells (-1) passable?
lethal_threshold: null   # occupancy values >= this are impassable
occupancy_channel: null  # add the occupancy channel
extra_layers: {}         # name -> this map's layer file, for models trained with extra layers
out: null          # output stem (<out>.npy/.pgm/.yaml); null: costmaps/<features>[_map<i>] beside the export folder
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-costmap
    header: |
      deep-irl-costmap: map features -> a Nav2 cost map (.npy, map_server .pgm + .yaml) with an export (docs/nav2.md).
        deep-irl-costmap export=runs/site/export features=maps/site.yaml
