algorithm: maxent     # maxent (Deep MaxEnt IRL) | apprenticeship (Abbeel & Ng 2004, linear reward)
steps: 300            # optimiser steps (maxent)
batch_maps: 16        # maps per step
eval_every: 100       # validation metrics every N steps (and at the end)
eval_paths: false     # also plan paths (success / MHD) at every validation; the final evaluation always does
eval_train: true      # report training-set metrics at the end
eval_batch_maps: 32
log_every: 25         # progress line every N steps
image_every: 100      # TensorBoard map images every N steps
image_maps: 3
checkpoint_every: 100
resume: false         # true: continue from <run dir>/checkpoints/last.safetensors (an error if there is none);
                      # auto: resume when it exists, else start; false: start (refused if the dir holds a run)
grad_clip: null
lr_schedule: constant   # constant | cosine: optim.lr decays to lr_min_factor x optim.lr at the last step
lr_min_factor: 0.1
warmup_steps: 0         # linear warm-up of the learning rate over the first steps
early_stop_patience: 0  # stop after this many validations (every eval_every steps) without a better val NLL; 0: never
track_visitation: true  # likelihood objective: also each batch's expected visitations (train/visitation_l1;
                        # one more forward pass per step: off for large maps)
diverge_factor: 2.0     # the divergence rule: a validation whose val NLL is NaN/inf or above diverge_factor x the lower
diverge_patience: 2     # of (the best val NLL so far, the untrained model's) never becomes best; diverge_patience of them
                        # in a row stop the run: exit 3, best.safetensors kept (0: never; docs/reliability.md)
select: last            # the model a run reports and exports: last (the last step) | best (best val NLL,
                        # checkpoints/best.safetensors)
objective: visitation   # visitation: MaxEnt gradient D - D_E (fast, no graph) | likelihood: exact demo NLL by autograd
reward_l2: 0.0         # penalty on the mean squared reward per map (keeps the loss bounded with stochastic dynamics)
device: cpu           # cpu | cuda | auto
threads: null         # torch CPU threads (null: torch's default)
apprenticeship:
  policy: soft        # the policy whose feature counts are matched: soft (MaxEnt) | hard (greedy optimal)
  iterations: 30
  tol: 1.0e-4
  reward_norm: 1.0    # ||w|| of the returned linear reward
success_tolerance: 0.1  # a planned path succeeds if it reaches the goal with true cost <= (1 + tol) x expert's
