# The lattice reward: r(s, p) = -len(p) x mean cell cost over p's swept cells - w . phi(p), with the
# cell cost from linear / cell_mlp / conv and learned penalties w >= 0. deep_irl.rewards.PoseLatticeReward
# (the primitives come from the dataset).
_target_: deep_irl.rewards.PoseLatticeReward
cell: cell_mlp        # linear | cell_mlp | conv: the network of the cell cost
cell_kwargs:          # its arguments (conv: hidden, dilations, head_depth)
  hidden: 32
  depth: 2
init_weight: 0.1      # initial value of each primitive penalty (turn, reverse, heading_change)
penalty_gain: 20.0    # w = softplus(gain * raw): the penalties learn at gain x the pace of the network
