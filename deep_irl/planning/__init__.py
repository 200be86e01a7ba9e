"""Planning: batched, differentiable soft value iteration and expected visitations.

Public API: :class:`PlannerSpec` (every planner setting of a run, validated once),
:func:`soft_value_iteration` -> :class:`SoftPlan`, :func:`expected_visitation`,
:func:`log_partition`, :func:`maxent_loss`, :func:`demo_log_likelihood`, :class:`Starts`,
:class:`Trajectories`, hard value iteration (:func:`value_iteration`, :func:`greedy_paths`: its
rollouts within a memory budget), least-cost search (:mod:`deep_irl.planning.search`).
"""

from deep_irl.planning.bellman import soft_backup
from deep_irl.planning.fixed_point import ConvergenceWarning
from deep_irl.planning.forward import policy_visitation
from deep_irl.planning.hard import HardPlan, greedy_paths, policy_evaluation, value_iteration
from deep_irl.planning.objectives import demo_log_likelihood, maxent_loss
from deep_irl.planning.plan import Fallback, SoftPlan
from deep_irl.planning.search import least_cost_path, path_cost
from deep_irl.planning.soft_vi import soft_value_iteration
from deep_irl.planning.spec import PlannerSpec, PlannerSpecError
from deep_irl.planning.starts import Starts
from deep_irl.planning.trajectories import Trajectories
from deep_irl.planning.visitation import expected_visitation, log_partition

__all__ = [
    "ConvergenceWarning",
    "Fallback",
    "HardPlan",
    "PlannerSpec",
    "PlannerSpecError",
    "least_cost_path",
    "path_cost",
    "policy_visitation",
    "policy_evaluation",
    "value_iteration",
    "greedy_paths",
    "SoftPlan",
    "Starts",
    "Trajectories",
    "demo_log_likelihood",
    "expected_visitation",
    "log_partition",
    "maxent_loss",
    "soft_backup",
    "soft_value_iteration",
]
