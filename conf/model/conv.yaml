# FCN with spatial context (3x3 / dilated layers, then 1x1). deep_irl.rewards.ConvReward
_target_: deep_irl.rewards.ConvReward
hidden: 32
dilations: [1, 2]
head_depth: 1
pointwise: 0          # 1x1 (per-cell) layers before the context layers; 0: context reads the raw features
context_dropout: 0.0  # channel dropout on the context layers' output in training
n_outputs: 1
output: free
