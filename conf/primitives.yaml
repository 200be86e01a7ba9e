# deep-irl-primitives: write a car's motion primitives in Nav2's lattice format (docs/car_lattice.md).
#   deep-irl-primitives out=car16.json                         # 16 headings, R = 1 m, 0.5 m cells
#   deep-irl-primitives headings=8 turning_radius=2.5 grid_resolution=0.05 reverse=true out=robot.json
defaults:
  - override hydra/job_logging: stdout   # console only: no log file in the current directory
  - override hydra/help: command         # --help: this command's settings only
  - _self_
out: primitives.json    # where to write (relative to the current directory)
headings: 16            # 8 or 16 lattice headings
turning_radius: 1.0     # minimum turning radius, metres
grid_resolution: 0.5    # metres per cell (the map's resolution)
turns: [1]              # heading steps of the turns: [1] = to the neighbouring headings, [1, 2] adds sharper ones
reverse: false          # add reversing copies (motion model reeds_shepp instead of ackermann)
reverse_turns: true     # with reverse: reverse the turns too (else only the straight)
search_cells: 12        # how far (cells) to look for the lattice point that ends a turn
hydra:
  run:
    dir: .
  output_subdir: null
  help:
    app_name: deep-irl-primitives
    header: |
      deep-irl-primitives: write a car's motion primitives in Nav2's lattice format (docs/car_lattice.md).
        deep-irl-primitives out=car16.json reverse=true
