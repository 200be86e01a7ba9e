# Demonstrations of one driving style on highway-env's TTC lattice with the traffic features
# (deep-irl-collect, docs/highway.md): highway-env's IDM / aggressive / defensive
# driver models, or the lattice value-iteration expert (vi).
defaults:
  - highway
  - _self_
style: idm               # idm | aggressive | defensive | vi
path: pkg://datasets/highway_${data.style}.npz
densities: [0.6, 1.0]    # train on the decisions collected at these vehicles_density values only
                         # (the files also hold 1.5, which experiment=highway_drivers never trains on)
target_speeds: [10, 15, 20, 25, 30]   # m/s, the ego's meta-action target speeds the file must have been
                         # collected with (meta.target_speeds; the loader refuses others): the lattice's
                         # speed layers. Mirrors deep_irl.envs.demos.DRIVER_TARGET_SPEEDS (docs/highway.md)
collisions: absorbing     # the lattices' collision rule the file must have been collected with
                         # (meta.collisions; deep_irl.envs.highway.COLLISION_RULES): a predicted collision
                         # absorbs the path until the horizon. Mirrors deep_irl.envs.demos.DRIVER_COLLISIONS
lane_changes: root        # the lattices' lane-change rule (meta.lane_changes; LANE_CHANGE_RULES): a path changes
                         # lane at the root only. Mirrors deep_irl.envs.demos.DRIVER_LANE_CHANGES
speed_labels: layer       # how the drivers' speed decisions are labelled (meta.speed_labels; deep_irl.envs.drivers
                         # .meta_action): FASTER / SLOWER where the ego's lattice speed layer changed over the
                         # step. Mirrors deep_irl.envs.drivers.SPEED_LABELS; files before it (threshold) are refused
