# @package _global_
# world_optuna for the conv presets: the shared search (learning rate, weight decay, channels,
# augmentation) plus conv's own options, selected on the validation maps:
#   deep-irl-train hparams_search=world_conv_optuna experiment=binaryworld_conv
# docs/results.md records the sweep run on the shipped conv presets.
defaults:
  - world_optuna

hydra:
  sweeper:
    params:
      model.pointwise: choice(0, 1, 2)
      model.context_dropout: choice(0.0, 0.25, 0.5)
