# Every planner setting of a run: one deep_irl.planning.PlannerSpec, validated when it is made
# (docs/mdp.md).
_target_: deep_irl.planning.PlannerSpec
horizon: demos     # demos: finite, T = longest demonstration of the batch (each enters at T - L);
                   # an int T; or null: discounted with gamma < 1
gamma: null        # null: 1.0 with a finite horizon
method: auto       # auto | log | partition
compile: auto      # auto / true / false: the fused step kernels through torch.compile (auto: maps of >= 65536 cells per batch; a warm-up of 20-70 s once per process)
memory_gb: 4       # budget for the recursion's kept slices; beyond it the plan keeps checkpoints and
                   # recomputes segments (memory ~ sqrt(T); docs/planner.md). null: keep every slice
horizon_factor: 1.0  # with horizon=demos: plan each demonstration of L states over ceil(factor * L) steps
reach_goal: false    # only trajectories that reach a goal count (goal-directed data; V_T = -inf)
align: end           # end: a demonstration ends at the horizon (or a goal); start: it starts at step 0
                     # (a prefix, e.g. one decision at a lattice's root; likelihood objective)
