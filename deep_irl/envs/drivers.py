"""highway-env's own driver models as experts, and their decisions as lattice meta-actions.

Why: a reward learned from the project's own lattice planner only recovers what the planner was
handed. highway-env ships driver models that are not ours: ``IDMVehicle`` (IDM longitudinal
control + MOBIL lane changes) and the ``AggressiveVehicle`` / ``DefensiveVehicle``
parameterisations of ``LinearVehicle``. :func:`install_driver` makes one of them drive the ego:
the model's class is created from the ego (``cls.create_from``), replaces it on the road and as
``env.vehicle`` / ``controlled_vehicles``, and then ignores the action passed to ``env.step``.

The model decides continuously (an acceleration and a target lane at every simulation step), so a
decision between two policy steps is read off what the vehicle did (:func:`meta_action`):

1. target lane: ``target_lane_index[2]`` after minus before; < 0: LANE_LEFT, > 0: LANE_RIGHT;
2. otherwise speed: the lattice speed layer the ego ends the step in (``speed_index``, the
   nearest target speed to its forward speed) against the one it started in; higher: FASTER,
   lower: SLOWER, the same: IDLE. This is the move the decision made on the lattice
   (FASTER / SLOWER are one speed layer there), so the label and the lattice agree: an earlier
   rule (``"threshold"``: +/- 1 m/s of speed change per step) labelled a driver braking gently
   inside its layer SLOWER, and the learned reward then found slowing down a rare, costly act
   and drove into slower leaders at density 1.5 (docs/highway_results.md);
3. a lane change *and* a change of speed layer in the same step: the lane change wins and the
   decision is flagged ``ambiguous``;
4. an action the lattice does not allow at the root (FASTER at its top speed, SLOWER at its
   bottom speed) becomes IDLE, flagged ``unavailable``.

The lattice needs the ego's speed index on its target-speed grid; :func:`driver_class` gives the
model a subclass with ``target_speeds`` (copied from the ego it replaces) and a ``speed_index``
that is the nearest grid speed to its actual speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from deep_irl.envs.highway import FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER

DRIVER_MODELS: dict[str, str] = {
    "idm": "highway_env.vehicle.behavior.IDMVehicle",
    "aggressive": "highway_env.vehicle.behavior.AggressiveVehicle",
    "defensive": "highway_env.vehicle.behavior.DefensiveVehicle",
}
"""Style name -> highway-env driver class (default parameters)."""

STYLES: tuple[str, ...] = ("idm", "aggressive", "defensive", "vi")
"""Every expert style: the three driver models and ``vi``, the project's lattice value-iteration
expert (kept for comparison)."""

SPEED_LABELS = "layer"
"""How the drivers' speed decisions are labelled (:func:`meta_action`), recorded as
``meta.speed_labels``: ``layer`` (the change of the ego's lattice speed layer over the step)."""

DESIRED_SPEED = 30.0
"""m/s: the driver models' target speed (the lattice's top speed), the same for every style, so
that styles differ by their class parameters only (the ego's own start target is 25 m/s)."""


def _check_style(style: str, allowed: tuple[str, ...]) -> None:
    if style not in allowed:
        raise ValueError(f"unknown driver style {style!r}: expected one of {', '.join(allowed)}")


@cache
def driver_class(style: str) -> type:
    """The driver model of ``style`` with the speed-grid interface the TTC lattice reads
    (``target_speeds``, ``speed_index``, ``index_to_speed``)."""
    _check_style(style, tuple(DRIVER_MODELS))
    from highway_env import utils

    base = utils.class_from_path(DRIVER_MODELS[style])

    def speed_index(self) -> int:
        return int(np.argmin(np.abs(self.target_speeds - self.speed)))

    def index_to_speed(self, index: int) -> float:
        return float(self.target_speeds[index])

    return type(
        f"{base.__name__}Ego",
        (base,),
        {
            "speed_index": property(speed_index),
            "index_to_speed": index_to_speed,
            "__doc__": f"{base.__name__} driving the ego, with a speed grid for the lattice.",
        },
    )


def install_driver(env: Any, style: str, desired_speed: float = DESIRED_SPEED) -> Any:
    """Replace the ego of ``env`` (after ``reset``) by the driver model of ``style``; returns it.

    From now on the model drives; the action given to ``env.step`` is ignored."""
    u = env.unwrapped
    old = u.vehicle
    new = driver_class(style).create_from(old)
    new.target_speeds = np.asarray(old.target_speeds, dtype=np.float64).copy()
    new.target_speed = float(desired_speed)
    if hasattr(new, "collecting_data"):
        new.collecting_data = False  # LinearVehicle would log features at every step
    vehicles = u.road.vehicles
    vehicles[vehicles.index(old)] = new
    u.controlled_vehicles = [new if v is old else v for v in u.controlled_vehicles]
    u.vehicle = new
    u.action_type.controlled_vehicle = new
    if hasattr(u, "observation_type") and hasattr(u.observation_type, "observer_vehicle"):
        u.observation_type.observer_vehicle = new
    return new


@dataclass(frozen=True)
class EgoSnapshot:
    """What the mapping reads of the ego at a policy step."""

    lane: int
    target_lane: int
    speed_index: int

    @classmethod
    def of(cls, env: Any) -> EgoSnapshot:
        ego = env.unwrapped.vehicle
        return cls(
            lane=int(ego.lane_index[2]),
            target_lane=int(ego.target_lane_index[2]),
            speed_index=int(ego.speed_index),
        )


@dataclass(frozen=True)
class MappedDecision:
    """A driver's decision between two policy steps as a meta-action.

    Attributes:
        action: the meta-action (highway-env's index).
        ambiguous: a lane change and a change of speed layer in the same step.
        unavailable: the raw action was not available at the lattice root and became IDLE.
    """

    action: int
    ambiguous: bool = False
    unavailable: bool = False


def meta_action(
    before: EgoSnapshot,
    after: EgoSnapshot,
    available: np.ndarray | None = None,
) -> MappedDecision:
    """The meta-action that best describes what the ego did from ``before`` to ``after``.

    Args:
        before / after: the ego at two consecutive policy steps.
        available: bool (5,) the actions the lattice allows at the root (None: all).
    """
    d_lane = after.target_lane - before.target_lane
    d_layer = after.speed_index - before.speed_index
    speed_act = FASTER if d_layer > 0 else SLOWER if d_layer < 0 else IDLE
    if d_lane != 0:
        action = LANE_LEFT if d_lane < 0 else LANE_RIGHT
        ambiguous = speed_act != IDLE
    else:
        action, ambiguous = speed_act, False
    if available is not None and not bool(np.asarray(available)[action]):
        return MappedDecision(IDLE, ambiguous, True)
    return MappedDecision(int(action), ambiguous, False)


class DriverPolicy:
    """A policy for :func:`deep_irl.eval.driving.drive_policy`: the driver model of ``style`` drives.

    Installed on the first call of an episode; returns IDLE, which the model ignores."""

    def __init__(self, style: str, desired_speed: float = DESIRED_SPEED) -> None:
        _check_style(style, tuple(DRIVER_MODELS))
        self.style = style
        self.desired_speed = desired_speed

    def __call__(self, env: Any) -> int:
        if not isinstance(env.unwrapped.vehicle, driver_class(self.style)):
            install_driver(env, self.style, self.desired_speed)
        return IDLE
