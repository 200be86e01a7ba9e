# deep-irl-costmap: map features -> a cost map with an exported model (docs/ros_maps.md).
export: ???        # an export folder (reward.onnx) or the .onnx file (deep-irl-export)
features: ???      # a ROS map_server .yaml, a deep-irl dataset .npz (with map_index) or a (C, H, W) .npy
map_index: 0       # which map of a dataset
passable: null     # with a .npy: an (H, W) bool .npy (default: all passable)
resolution: null   # with a .npy: metres per cell (default 1)
origin: null       # with a .npy: [x, y] of the lower-left corner (default [0, 0])
distance_clip: null  # with a ROS map: clip obstacle distances (metres), as in training
out: costmap       # output stem: <out>.npy, <out>.pgm, <out>.yaml
hydra:
  run:
    dir: outputs/costmap/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
