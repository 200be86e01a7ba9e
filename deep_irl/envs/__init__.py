"""Driving environments: highway-env's time-to-collision lattice, its expert and closed-loop evaluation.

``deep_irl.envs.highway`` builds the lattice (states, transitions, node features, reward) at a
decision step; ``deep_irl.envs.driving`` holds policies (the lattice-planning expert, a planner for
any node reward, IDLE, random), :func:`evaluate` (:func:`merge_evaluations` joins chunks of it)
and :func:`record_episode`. Importing this package does not import highway-env; the functions that need it do.
"""

from deep_irl.envs.driving import (
    Decision,
    LatticePlanner,
    RandomPolicy,
    evaluate,
    expert_policy,
    idle_policy,
    merge_evaluations,
    plan_root,
    record_episode,
    run_episode,
)
from deep_irl.envs.highway import (
    ACTION_NAMES,
    COLLISION_RULES,
    EXPERT_ENV_CONFIG,
    EXPERT_SETTINGS,
    FEATURE_NAMES,
    HighwaySettings,
    Lattice,
    build_lattice,
    lattices_to_mdp,
    make_env,
    node_features,
    settings_lattice,
    stack_features,
    stack_rewards,
)

__all__ = [
    "ACTION_NAMES",
    "COLLISION_RULES",
    "EXPERT_ENV_CONFIG",
    "EXPERT_SETTINGS",
    "FEATURE_NAMES",
    "Decision",
    "HighwaySettings",
    "Lattice",
    "LatticePlanner",
    "RandomPolicy",
    "build_lattice",
    "evaluate",
    "expert_policy",
    "idle_policy",
    "lattices_to_mdp",
    "make_env",
    "merge_evaluations",
    "node_features",
    "plan_root",
    "record_episode",
    "run_episode",
    "settings_lattice",
    "stack_features",
    "stack_rewards",
]
