# deep-irl-collect: demonstrations of highway-env's drivers (and the lattice VI expert) on the TTC
# lattice, one dataset per style: <out>/highway_<style>.npz (docs/highway.md).
#   deep-irl-collect                                   # the shipped protocol: 4 styles x 3 densities x 67 episodes
#   deep-irl-collect style=idm episodes=10 out=data    # a quick set of one style
#   deep-irl-collect style=vi traffic=false target_speeds=null collisions=terminal lane_changes=any densities=[0.6] out=data
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
style: [idm, aggressive, defensive, vi]  # one style or a list: idm | aggressive | defensive (highway-env's drivers) | vi (the lattice value-iteration expert)
densities: [0.6, 1.0, 1.5]   # vehicles_density values; every style drives episodes at each
episodes: 67                 # episodes per density and style
seed: 0                      # episode k at every density is env.reset(seed=seed + k); evaluation seeds start at 100000
target_speeds: [10, 15, 20, 25, 30]   # m/s, the ego's DiscreteMetaAction targets (the lattice's speed layers); null: highway-env's 20/25/30
collisions: absorbing        # the lattices' collision rule: absorbing | terminal
lane_changes: root           # the lattices' lane-change rule: root | any
traffic: true                # add the traffic node features (experiment=highway_drivers); false: the TTC features only
keep_crashed: false          # keep crashed episodes (flagged in extras.crashed) instead of dropping them
workers: 1                   # styles collected in parallel processes
out: data                    # folder for highway_<style>.npz and highway_drivers_summary.json (relative to the current directory)
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-collect
    header: |
      deep-irl-collect: demonstrations of highway-env's drivers (and the VI expert) on the TTC lattice, one dataset per style.
        deep-irl-collect style=idm episodes=10 out=data
