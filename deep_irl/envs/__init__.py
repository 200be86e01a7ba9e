"""Driving environments: highway-env's time-to-collision lattice, its experts and policies.

``deep_irl.envs.highway`` builds the lattice (states, transitions, node features, reward) at a
decision step; ``deep_irl.envs.policies`` holds policies (the lattice-planning expert, a planner
for any node reward, IDLE, random); ``deep_irl.envs.drivers`` highway-env's own driver models;
``deep_irl.envs.demos`` collects their demonstrations. Closed-loop evaluation is
:mod:`deep_irl.eval.driving`. Importing this package does not import highway-env; the functions
that need it do.
"""

from deep_irl.envs.highway import (
    ACTION_NAMES,
    COLLISION_RULES,
    EXPERT_ENV_CONFIG,
    EXPERT_SETTINGS,
    FEATURE_NAMES,
    HighwaySettings,
    TTCLattice,
    build_lattice,
    lattices_to_mdp,
    make_env,
    node_features,
    settings_lattice,
    stack_features,
    stack_rewards,
)
from deep_irl.envs.policies import (
    Decision,
    RandomPolicy,
    TTCPlanner,
    expert_policy,
    idle_policy,
    plan_root,
)

__all__ = [
    "ACTION_NAMES",
    "COLLISION_RULES",
    "EXPERT_ENV_CONFIG",
    "EXPERT_SETTINGS",
    "FEATURE_NAMES",
    "Decision",
    "HighwaySettings",
    "TTCLattice",
    "TTCPlanner",
    "RandomPolicy",
    "build_lattice",
    "expert_policy",
    "idle_policy",
    "lattices_to_mdp",
    "make_env",
    "node_features",
    "plan_root",
    "settings_lattice",
    "stack_features",
    "stack_rewards",
]
