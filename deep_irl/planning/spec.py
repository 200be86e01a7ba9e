"""Every planner setting of a run in one frozen, validated object: :class:`PlannerSpec`.

What is planned (the MaxEnt distribution the demonstrations are scored under):

* ``horizon``: ``"demos"`` (finite; each batch plans T = its longest demonstration, each
  demonstration entering at T - L), an int T, or None (discounted, stationary policy);
* ``gamma``: the discount; 1.0 with a finite horizon unless given, required (< 1) without;
* ``reach_goal``: only trajectories that reach a goal within their horizon count (V_T = -inf);
* ``align``: ``"end"`` (a demonstration of L states is the last L steps of its plan) or
  ``"start"`` (it is a prefix starting at step 0; needs an int horizon);
* ``horizon_factor``: with ``"demos"``, each demonstration of L states is planned over
  ceil(factor * L) steps (room for detours).

How it is computed (the same plan either way):

* ``method``: ``"auto"``, ``"log"`` or ``"partition"`` (:func:`soft_value_iteration`);
* ``compile``: ``True``, ``False`` or ``"auto"``: the fused step kernels through ``torch.compile``
  (``"auto"``: where a step is large enough to pay, :mod:`~deep_irl.planning.compiled`);
* ``memory_gb``: the budget (GiB) for the recursion's kept slices; a plan that would need more
  keeps checkpoints and recomputes segments in its forward pass (:mod:`~deep_irl.planning.checkpoints`;
  null: keep every slice).

The spec is validated once, when it is made (``conf/planner/default.yaml`` builds it with
``_target_``); everything downstream (the problem, the fitting loop, evaluation, the
apprenticeship baseline) takes it whole. A refused value raises :class:`PlannerSpecError` naming
the field; the app layer names the config key instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from deep_irl.errors import SettingError
from deep_irl.planning.checkpoints import DEFAULT_MEMORY_GB

HORIZON_MODES = ("demos",)
ALIGNS = ("end", "start")
METHODS = ("auto", "log", "partition")


class PlannerSpecError(SettingError):
    """A planner setting is not allowed; ``setting`` is the :class:`PlannerSpec` field."""


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


@dataclass(frozen=True)
class PlannerSpec:
    """The planner settings of a run (module docstring). ``gamma`` is resolved on creation
    (1.0 for a finite horizon given None), so ``spec.gamma`` is always a float."""

    horizon: int | str | None = "demos"
    gamma: float | None = None
    reach_goal: bool = False
    align: str = "end"
    horizon_factor: float = 1.0
    method: str = "auto"
    compile: bool | str = "auto"
    memory_gb: float | None = DEFAULT_MEMORY_GB

    def __post_init__(self) -> None:
        h = self.horizon
        if not (h is None or h in HORIZON_MODES or (_is_int(h) and h >= 1)):
            raise PlannerSpecError(
                "horizon",
                h,
                "demos (the longest demonstration of each batch), an integer >= 1, or null (discounted)",
            )
        g = self.gamma
        if h is None:
            if not (_is_number(g) and 0.0 <= float(g) < 1.0):
                raise PlannerSpecError(
                    "gamma", g, "a number in [0, 1)", "a discounted plan (horizon null) needs gamma < 1"
                )
        elif g is not None and not (_is_number(g) and 0.0 < float(g) <= 1.0):
            raise PlannerSpecError("gamma", g, "a number in (0, 1], or null (1.0) with a finite horizon")
        object.__setattr__(self, "gamma", 1.0 if g is None else float(g))
        if not isinstance(self.reach_goal, bool):
            raise PlannerSpecError("reach_goal", self.reach_goal, "true or false")
        if not (isinstance(self.compile, bool) or self.compile == "auto"):
            raise PlannerSpecError("compile", self.compile, "true, false or auto")
        if self.reach_goal and h is None:
            raise PlannerSpecError("reach_goal", True, "false with a discounted plan (horizon null)")
        if self.align not in ALIGNS:
            raise PlannerSpecError("align", self.align, "end or start")
        if self.align == "start" and not _is_int(h):
            raise PlannerSpecError(
                "align", "start", "end unless the horizon is an integer", f"horizon is {h}"
            )
        f = self.horizon_factor
        if not (_is_number(f) and float(f) >= 1.0):
            raise PlannerSpecError("horizon_factor", f, "a number >= 1")
        object.__setattr__(self, "horizon_factor", float(f))
        mg = self.memory_gb
        if mg is not None and not (_is_number(mg) and float(mg) > 0):
            raise PlannerSpecError("memory_gb", mg, "a number of GiB > 0, or null (keep every slice)")
        if mg is not None:
            object.__setattr__(self, "memory_gb", float(mg))
        if self.method not in METHODS:
            raise PlannerSpecError("method", self.method, "auto, log or partition")
        if self.method == "partition" and (h is None or self.reach_goal or self.gamma != 1.0):
            raise PlannerSpecError(
                "method",
                "partition",
                "auto or log here",
                "the partition form plans finite horizons with gamma 1 and without reach_goal",
            )

    @property
    def finite(self) -> bool:
        """A finite-horizon plan (else discounted)."""
        return self.horizon is not None

    def kwargs(self, horizon: int | None, *, how: bool = True) -> dict:
        """Keyword arguments of :func:`~deep_irl.planning.soft_value_iteration` and
        :func:`~deep_irl.planning.maxent_loss` for a batch planned over ``horizon`` steps: what is
        planned (horizon, gamma, reach_goal) and, with ``how``, how (method, compile, memory_gb).
        :func:`~deep_irl.planning.demo_log_likelihood` takes ``how=False`` (it plans in log space)."""
        kw: dict = {"horizon": horizon, "gamma": self.gamma}
        if self.reach_goal:
            kw["reach_goal"] = True
        if how:
            kw["method"], kw["compile"], kw["memory_gb"] = self.method, self.compile, self.memory_gb
        return kw
