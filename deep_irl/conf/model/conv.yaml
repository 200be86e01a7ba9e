# FCN with spatial context (3x3 / dilated layers, then 1x1). deep_irl.rewards.ConvReward
_target_: deep_irl.rewards.ConvReward
hidden: 32
dilations: [1, 2]
head_depth: 1
n_outputs: 1
output: free
