# Procedural outdoor navigation maps with goals (deep-irl-worlds, docs/worlds.md). Your own maps and
# recordings: deep-irl-data (docs/nav2.md), then data.path=<its file>.
path: pkg://datasets/navigation.npz   # a file shipped in the package; your own: data.path=my/data.npz (relative to the current directory)
split: [0.6, 0.2, 0.2]   # train / val / test, by terrain (map_group)
split_seed: 0
demos_per_map: null      # keep at most this many demonstrations per training map (null: all)
max_maps: null           # use only the first maps of the file (tests, debugging)
world_gamma: null        # discount for EVD; null: the dataset's meta.gamma
windows: null            # train on a window around each demonstration: its bounding box grown by this
                         # many cells (large maps; held-out maps stay whole; deep_irl/data/windows.py)
augment: none            # none | flips | d4: the training maps under the grid's symmetries (deep_irl/data/augment.py;
                         # valid for 4/8-connected moves and features without a direction)
incomplete: truncate     # demonstrations that stop before their map's goal (cut short): truncate (their
                         # likelihood up to where they stop) | drop (leave them out) | error (docs/reliability.md)
max_array_gb: 4          # refuse a dataset array larger than this, before reading it (a damaged or hostile header)
