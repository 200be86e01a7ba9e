"""highway-env's time-to-collision (TTC) lattice: states, transitions, node features, reward.

At each decision step of a highway-env environment whose ego vehicle tracks discrete target
speeds (``DiscreteMetaAction``: highway, highway-fast, merge, roundabout, exit), the lattice is
the finite MDP of ``highway_env.envs.common.finite_mdp.finite_mdp``, rebuilt here because
``env.to_finite_mdp()`` needs the ``finite_mdp`` package (not on PyPI):

* states: (speed index h, lane i, time step j) on the TTC grid of shape (V, L, T), flattened
  with ``np.ravel_multi_index`` (index = (h * L + i) * T + j); V target speeds, L lanes of the
  ego's road, T = horizon / time_quantization steps (time_quantization = 1 / policy_frequency,
  as ``AbstractEnv.to_finite_mdp`` uses).
* actions: highway-env's meta-actions in its order, LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER.
* transitions: ``finite_mdp.transition_model`` itself (every action advances j by one; lane
  changes move i by -1 / +1; FASTER / SLOWER move h by +1 / -1 only at j = 0; all clipped to
  the grid).
* terminal: collision nodes (TTC grid == 1) or the last time step j = T - 1. With the
  ``absorbing`` collision rule (:data:`COLLISION_RULES`) a collision node before the last step is
  not terminal: it keeps its node (every action leads back to it, only IDLE is offered) until the
  horizon, so that every path from the root is T nodes long.
* available: at the root, exactly ``env.action_type.get_available_actions()``; elsewhere the
  same rule applied to the node (IDLE always; a lane change if that lane exists; FASTER / SLOWER
  only at j = 0 and not at the top / bottom speed: later they would be copies of IDLE).
* reward: the finite MDP's state reward, collision_reward * grid + right_lane_reward * i / (L - 1)
  + high_speed_reward * h / (V - 1), plus lane_change_reward for LANE_LEFT / LANE_RIGHT.

docs/highway.md documents the node features. :data:`EXPERT_SETTINGS` holds the environment
settings under which the lattice-planning expert is measured.
"""

from __future__ import annotations

import copy
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import torch

from deep_irl.envs.traffic import TRAFFIC_FEATURE_NAMES, traffic_features
from deep_irl.mdp import TabularMDP

ACTION_NAMES: tuple[str, ...] = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
N_ACTIONS = 5

FEATURE_NAMES: tuple[str, ...] = (
    "risk",
    "collision",
    "risk_ahead",
    "time_to_risk",
    "risk_left",
    "risk_right",
    "lane",
    "rightmost",
    "speed",
    "time",
    "last_step",
    "bias",
)
"""Node features, each in [0, 1] (docs/highway.md):

risk: TTC grid value at the node (0, 0.5 near-miss margin, 1 collision);
collision: 1 where risk == 1 (a terminal collision node);
risk_ahead: max risk over the later time steps of the same (speed, lane), 0 at the last step;
time_to_risk: steps from j to the first k >= j with risk > 0 in the same (speed, lane), over
    T - 1; 1 when there is none;
risk_left / risk_right: risk of the neighbouring lane at the same (speed, time); 1 off the road;
lane: i / max(L - 1, 1) (0 left-most, 1 right-most; highway-env's right-lane term);
rightmost: 1 in the right-most lane;
speed: h / max(V - 1, 1) (highway-env's lattice speed term);
time: j / max(T - 1, 1);
last_step: 1 at j = T - 1 (the end-of-horizon terminal nodes);
bias: 1 on every real node (0 on padding).
"""

DRIVER_FEATURE_NAMES: tuple[str, ...] = FEATURE_NAMES + TRAFFIC_FEATURE_NAMES
""":data:`FEATURE_NAMES` plus the traffic features of deep_irl.envs.traffic (``traffic=True``)."""

DEFAULT_HORIZON_S = 10.0

COLLISION_RULES: tuple[str, ...] = ("terminal", "absorbing")
"""What a predicted collision node is on the lattice (docs/highway.md "Collision nodes"):

* ``terminal`` (highway-env's finite MDP): the path ends there and collects nothing after it.
  Right for the environment's own reward, which is >= 0 on every node but a collision, so ending
  early is a loss.
* ``absorbing``: the path stays in the collision node (a self-loop; only IDLE) until the horizon
  and collects its reward at every remaining step. Every path from the root then has the same
  length, so adding a constant to a *learned* reward changes no decision. Under ``terminal`` a
  learned reward that is negative on ordinary nodes makes an early predicted collision a way out
  of paying them: measured on the drivers' experiment at density 1.5, the reward learned from
  IDM chose FASTER towards a slower leader 15 m ahead because the collision node ended the sum
  (docs/highway_results.md).
"""

LANE_CHANGE_RULES: tuple[str, ...] = ("any", "root")
"""When the lattice lets a path change lane (docs/highway.md "Lane changes"):

* ``any`` (highway-env's finite MDP): at every node, so a plan may weave through the predicted
  traffic with lane changes seconds ahead;
* ``root``: at the root only; afterwards a path keeps its lane to the horizon (the policy still
  re-plans, and may change lane, at every decision). Measured on the drivers' experiment at
  density 1.5: the crashes left under ``any`` were starts where the best plan after IDLE dodged a
  predicted collision by lane changes 1-3 s ahead, which the traffic then did not allow.
"""

EXPERT_ENV_CONFIG: dict[str, Any] = {
    "simulation_frequency": 15,
    "vehicles_density": 0.6,
}
"""highway-env config overrides for the lattice expert on highway-fast-v0: it crashed in 1 of 100
episodes (seeds 0-99) with these, 7 of 50 with simulation_frequency 15 alone (docs/highway.md has
the measurements and the command). Kept in sync with conf/collect_highway.yaml."""


def check_lattice_rules(collisions: str, lane_changes: str) -> None:
    """Raise a ValueError naming the allowed values unless ``collisions`` is one of
    :data:`COLLISION_RULES` and ``lane_changes`` one of :data:`LANE_CHANGE_RULES`."""
    for what, rule, allowed in (
        ("collision", collisions, COLLISION_RULES),
        ("lane-change", lane_changes, LANE_CHANGE_RULES),
    ):
        if rule not in allowed:
            raise ValueError(f"unknown {what} rule {rule!r}: expected one of {', '.join(allowed)}")


@dataclass(frozen=True)
class HighwaySettings:
    """Everything that defines a driving task: env id, config overrides, lattice horizon.

    Attributes:
        env_id: a highway-env id (registered by ``import highway_env``).
        config: overrides applied with ``env.configure`` before the first reset.
        horizon_s: the lattice's prediction horizon in seconds (finite_mdp's ``horizon``).
        time_quantization: seconds per lattice step; None: 1 / policy_frequency (as
            ``to_finite_mdp``).
        max_steps: cap on decisions per episode (None: the env's own duration).
        traffic: add the traffic node features (:data:`DRIVER_FEATURE_NAMES`) to the lattice.
        collisions: what a predicted collision node is, one of :data:`COLLISION_RULES`.
        lane_changes: where a path may change lane, one of :data:`LANE_CHANGE_RULES`.
    """

    env_id: str = "highway-fast-v0"
    config: Mapping[str, Any] = field(default_factory=lambda: dict(EXPERT_ENV_CONFIG))
    horizon_s: float = DEFAULT_HORIZON_S
    time_quantization: float | None = None
    max_steps: int | None = None
    traffic: bool = False
    collisions: str = "terminal"
    lane_changes: str = "any"

    def __post_init__(self) -> None:
        check_lattice_rules(self.collisions, self.lane_changes)

    def replace(self, **changes: Any) -> HighwaySettings:
        """A copy with some fields changed."""
        kw = {
            "env_id": self.env_id,
            "config": dict(self.config),
            "horizon_s": self.horizon_s,
            "time_quantization": self.time_quantization,
            "max_steps": self.max_steps,
            "traffic": self.traffic,
            "collisions": self.collisions,
            "lane_changes": self.lane_changes,
        }
        kw.update(changes)
        return HighwaySettings(**kw)


EXPERT_SETTINGS = HighwaySettings()
"""The single source of the expert's settings (highway-fast-v0 + :data:`EXPERT_ENV_CONFIG`)."""


def quiet_pygame() -> None:
    """Keep pygame / SDL off the console when highway-env renders (a recorded episode): its
    banner, the ALSA errors of opening a sound card (driving plays no sound: SDL's dummy audio
    driver) and the complaint about an unset XDG_RUNTIME_DIR (a private folder of this user's is
    given). The video driver is left alone: a dummy one renders black frames. Settings the user
    made are kept."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    if not os.environ.get("XDG_RUNTIME_DIR"):
        folder = os.path.join(tempfile.gettempdir(), f"deep-irl-runtime-{os.getuid()}")
        try:
            os.makedirs(folder, mode=0o700, exist_ok=True)
            if os.stat(folder).st_uid != os.getuid():
                folder = tempfile.mkdtemp(prefix="deep-irl-runtime-")
        except OSError:
            return
        os.environ["XDG_RUNTIME_DIR"] = folder


def make_env(settings: HighwaySettings = EXPERT_SETTINGS, render_mode: str | None = None) -> Any:
    """``gym.make(settings.env_id)`` with ``settings.config`` applied (call ``reset`` next); pygame
    kept quiet (:func:`quiet_pygame`)."""
    quiet_pygame()
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the envs)

    env = gym.make(settings.env_id, render_mode=render_mode)
    env.unwrapped.configure(copy.deepcopy(dict(settings.config)))
    return env


def time_quantization(env: Any, settings: HighwaySettings | None = None) -> float:
    """Seconds per lattice step: the settings' value, else 1 / policy_frequency."""
    if settings is not None and settings.time_quantization is not None:
        return float(settings.time_quantization)
    return 1.0 / float(env.unwrapped.config["policy_frequency"])


@dataclass
class TTCLattice:
    """One TTC lattice, built at one decision step.

    Attributes:
        next_state: int64 (S, A) successor of each action (transition_model).
        available: bool (S, A) actions the env allows at each node.
        terminal: bool (S,) collision or last time step (padding nodes are terminal too).
        features: float32 (S, F), names in ``feature_names``.
        env_reward: float64 (S,) the finite MDP's state reward.
        action_reward: float64 (A,) the finite MDP's action reward (lane_change_reward).
        root: the ego's node (speed_index, lane, 0).
        grid: the TTC grid (V, L, T).
        speeds: (V,) the target speeds in m/s.
        n_real: nodes that belong to the grid (V * L * T); nodes beyond are padding.
    """

    next_state: np.ndarray
    available: np.ndarray
    terminal: np.ndarray
    features: np.ndarray
    feature_names: tuple[str, ...]
    env_reward: np.ndarray
    action_reward: np.ndarray
    root: int
    grid: np.ndarray
    speeds: np.ndarray
    n_real: int

    @property
    def shape(self) -> tuple[int, int, int]:
        """(V, L, T): speeds, lanes, time steps."""
        return tuple(int(x) for x in self.grid.shape)  # type: ignore[return-value]

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    @property
    def horizon(self) -> int:
        """T: the number of nodes on the longest path from the root (the planning horizon)."""
        return self.shape[2]

    def decode(self, s: int | np.ndarray) -> tuple[Any, Any, Any]:
        """Node index -> (speed index, lane, time step)."""
        return np.unravel_index(s, self.shape)

    def encode(self, h: int | np.ndarray, i: int | np.ndarray, j: int | np.ndarray) -> Any:
        """(speed index, lane, time step) -> node index."""
        return np.ravel_multi_index((h, i, j), self.shape)

    @property
    def root_state(self) -> tuple[int, int, int]:
        h, i, j = self.decode(self.root)
        return int(h), int(i), int(j)

    def root_actions(self) -> np.ndarray:
        """The actions available at the root (int array)."""
        return np.flatnonzero(self.available[self.root])

    def state_action_reward(self) -> np.ndarray:
        """The env reward in the planner's state-action form (A, S), equivalent to the state
        reward plus ``action_reward`` under deep_irl's semantics.

        The planner gives terminal nodes no reward under a state-action reward, so a terminal
        successor's arrival reward is folded into the transition:
        r(s, a) = r(s) + r_a(a) + [s' terminal] r(s'), s' = next_state[s, a].
        """
        r = self.env_reward
        nxt = self.next_state
        out = r[:, None] + self.action_reward[None, :] + np.where(self.terminal[nxt], r[nxt], 0.0)
        return np.ascontiguousarray(out.T)

    def padded(self, n_states: int) -> TTCLattice:
        """This lattice with terminal, unreachable padding nodes up to ``n_states`` (features 0)."""
        S = self.n_states
        if n_states < S:
            raise ValueError(f"cannot pad a lattice of {S} nodes to {n_states}")
        if n_states == S:
            return self
        extra = n_states - S
        pad = np.arange(S, n_states, dtype=np.int64)
        return TTCLattice(
            next_state=np.concatenate([self.next_state, np.repeat(pad[:, None], N_ACTIONS, 1)]),
            available=np.concatenate([self.available, np.zeros((extra, N_ACTIONS), bool)]),
            terminal=np.concatenate([self.terminal, np.ones(extra, bool)]),
            features=np.concatenate([self.features, np.zeros((extra, self.features.shape[1]), np.float32)]),
            feature_names=self.feature_names,
            env_reward=np.concatenate([self.env_reward, np.zeros(extra)]),
            action_reward=self.action_reward,
            root=self.root,
            grid=self.grid,
            speeds=self.speeds,
            n_real=self.n_real,
        )


# ---------------------------------------------------------------------- the TTC grid
def ttc_grid(env: Any, quantization: float, horizon_s: float = DEFAULT_HORIZON_S) -> np.ndarray:
    """highway-env's ``compute_ttc_grid`` (V, L, T).

    highway-env indexes the grid with the other vehicle's lane id without a bounds check; on
    roads where that overflows (IndexError), the same computation is repeated here with such
    vehicles skipped.
    """
    from highway_env.envs.common.finite_mdp import compute_ttc_grid

    u = env.unwrapped
    try:
        return compute_ttc_grid(u, quantization, horizon_s)
    except IndexError:
        return _ttc_grid_checked(u, quantization, horizon_s)


def _ttc_grid_checked(env: Any, time_quantization: float, horizon: float) -> np.ndarray:
    """compute_ttc_grid line by line, skipping lane ids outside the grid."""
    from highway_env import utils

    vehicle = env.vehicle
    road_lanes = env.road.network.all_side_lanes(env.vehicle.lane_index)
    grid = np.zeros((vehicle.target_speeds.size, len(road_lanes), int(horizon / time_quantization)))
    for speed_index in range(grid.shape[0]):
        ego_speed = vehicle.index_to_speed(speed_index)
        for other in env.road.vehicles:
            if (other is vehicle) or (ego_speed == other.speed):
                continue
            margin = other.LENGTH / 2 + vehicle.LENGTH / 2
            for m, cost in [(0, 1), (-margin, 0.5), (margin, 0.5)]:
                distance = vehicle.lane_distance_to(other) + m
                other_projected_speed = other.speed * np.dot(other.direction, vehicle.direction)
                ttc = distance / utils.not_zero(ego_speed - other_projected_speed)
                if ttc < 0:
                    continue
                if env.road.network.is_connected_road(
                    vehicle.lane_index, other.lane_index, route=vehicle.route, depth=3
                ):
                    if len(env.road.network.all_side_lanes(other.lane_index)) == len(
                        env.road.network.all_side_lanes(vehicle.lane_index)
                    ):
                        lane = [other.lane_index[2]]
                    else:
                        lane = list(range(grid.shape[1]))
                    lane = [x for x in lane if 0 <= x < grid.shape[1]]
                    for time in [int(ttc / time_quantization), int(np.ceil(ttc / time_quantization))]:
                        if 0 <= time < grid.shape[2] and lane:
                            grid[speed_index, lane, time] = np.maximum(grid[speed_index, lane, time], cost)
    return grid


# ---------------------------------------------------------------------- lattice tables
def transition_table(shape: tuple[int, int, int]) -> np.ndarray:
    """int64 (S, A): ``finite_mdp.transition_model`` on a grid of ``shape``, flattened."""
    from highway_env.envs.common.finite_mdp import transition_model

    grid = np.zeros(shape)
    fn = partial(transition_model, grid=grid)
    nxt = np.fromfunction(fn, tuple(shape) + (N_ACTIONS,), dtype=int)
    return np.reshape(nxt, (int(np.prod(shape)), N_ACTIONS)).astype(np.int64)


def availability_table(shape: tuple[int, int, int]) -> np.ndarray:
    """bool (S, A): get_available_actions' rule at every node (IDLE; lane changes inside the road;
    FASTER / SLOWER at j = 0 below the top / above the bottom speed)."""
    V, L, T = shape
    h, i, j = np.meshgrid(np.arange(V), np.arange(L), np.arange(T), indexing="ij")
    av = np.zeros((V, L, T, N_ACTIONS), dtype=bool)
    av[..., IDLE] = True
    av[..., LANE_LEFT] = i > 0
    av[..., LANE_RIGHT] = i < L - 1
    av[..., FASTER] = (j == 0) & (h < V - 1)
    av[..., SLOWER] = (j == 0) & (h > 0)
    return av.reshape(-1, N_ACTIONS)


def node_features(grid: np.ndarray) -> np.ndarray:
    """float32 (S, F) features of every node of a TTC grid (:data:`FEATURE_NAMES`)."""
    V, L, T = grid.shape
    g = np.asarray(grid, dtype=np.float64)
    h, i, j = np.meshgrid(np.arange(V), np.arange(L), np.arange(T), indexing="ij")
    # max risk strictly after j (same speed and lane)
    later = np.zeros_like(g)
    if T > 1:
        rev = np.maximum.accumulate(g[..., ::-1], axis=-1)[..., ::-1]  # max over k >= j
        later[..., :-1] = rev[..., 1:]
    # steps to the first risky node at or after j
    risky = g > 0
    idx = np.where(risky, j, T + T)
    first = np.minimum.accumulate(idx[..., ::-1], axis=-1)[..., ::-1]
    ttr = np.where(first < T + T, (first - j) / max(T - 1, 1), 1.0)
    left = np.ones_like(g)
    left[:, 1:, :] = g[:, :-1, :]
    right = np.ones_like(g)
    right[:, :-1, :] = g[:, 1:, :]
    feats = [
        g,
        (g >= 1.0).astype(np.float64),
        later,
        np.clip(ttr, 0.0, 1.0),
        left,
        right,
        i / max(L - 1, 1),
        (i == L - 1).astype(np.float64),
        h / max(V - 1, 1),
        j / max(T - 1, 1),
        (j == T - 1).astype(np.float64),
        np.ones_like(g),
    ]
    return np.stack([f.reshape(-1) for f in feats], axis=-1).astype(np.float32)


def lattice_reward(grid: np.ndarray, config: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The finite MDP's reward: state reward (S,) and action reward (A,), as finite_mdp builds it."""
    V, L, T = grid.shape
    lanes = np.arange(L) / max(L - 1, 1)
    speeds = np.arange(V) / max(V - 1, 1)
    state = (
        float(config.get("collision_reward", 0)) * grid
        + float(config.get("right_lane_reward", 0)) * np.tile(lanes[None, :, None], (V, 1, T))
        + float(config.get("high_speed_reward", 0)) * np.tile(speeds[:, None, None], (1, L, T))
    )
    lc = float(config.get("lane_change_reward", 0) or 0)
    return np.ravel(state).astype(np.float64), np.array([lc, 0.0, lc, 0.0, 0.0])


def build_lattice(
    env: Any,
    horizon_s: float = DEFAULT_HORIZON_S,
    quantization: float | None = None,
    traffic: bool = False,
    collisions: str = "terminal",
    lane_changes: str = "any",
) -> TTCLattice:
    """The TTC lattice of ``env``'s current state (a gym env or its unwrapped highway-env).

    Args:
        env: a highway-env environment with a ``DiscreteMetaAction`` ego (5 meta-actions).
        horizon_s: the prediction horizon in seconds.
        quantization: seconds per step; None: 1 / policy_frequency.
        traffic: append the traffic features (deep_irl.envs.traffic; names
            :data:`DRIVER_FEATURE_NAMES`).
        collisions: ``terminal`` or ``absorbing`` (:data:`COLLISION_RULES`).
        lane_changes: ``any`` or ``root`` (:data:`LANE_CHANGE_RULES`).
    """
    check_lattice_rules(collisions, lane_changes)
    u = env.unwrapped
    actions = getattr(u.action_type, "actions", None)
    if actions is None or tuple(actions[k] for k in range(len(actions))) != ACTION_NAMES:
        raise ValueError(
            f"build_lattice needs DiscreteMetaAction with all 5 meta-actions {ACTION_NAMES}, got {actions}"
        )
    ego = u.vehicle
    if not hasattr(ego, "speed_index"):
        raise ValueError("build_lattice: the ego vehicle has no speed index (use a DiscreteMetaAction env)")
    dt = 1.0 / float(u.config["policy_frequency"]) if quantization is None else float(quantization)
    grid = ttc_grid(u, dt, horizon_s)
    shape = tuple(int(x) for x in grid.shape)
    if shape[2] < 2:
        raise ValueError(f"the lattice needs at least 2 time steps, got horizon {horizon_s} s / step {dt} s")
    root = int(np.ravel_multi_index((int(ego.speed_index), int(ego.lane_index[2]), 0), shape))
    available = availability_table(shape)  # type: ignore[arg-type]
    root_av = np.zeros(N_ACTIONS, dtype=bool)
    root_av[list(u.action_type.get_available_actions())] = True
    if lane_changes == "root":
        later = np.arange(grid.size) % shape[2] > 0
        available[later, LANE_LEFT] = False
        available[later, LANE_RIGHT] = False
    available[root] = root_av
    next_state = transition_table(shape)  # type: ignore[arg-type]
    terminal = (grid == 1).reshape(-1).copy()
    terminal |= np.arange(grid.size) % shape[2] == shape[2] - 1
    if collisions == "absorbing":
        next_state, available, terminal = absorb_collisions(next_state, available, grid, root)
    state_r, action_r = lattice_reward(grid, u.config)
    features, names = node_features(grid), FEATURE_NAMES
    if traffic:
        extra = traffic_features(env, shape, np.asarray(ego.target_speeds), dt)  # type: ignore[arg-type]
        features, names = np.concatenate([features, extra], axis=1), DRIVER_FEATURE_NAMES
    return TTCLattice(
        next_state=next_state,
        available=available,
        terminal=terminal,
        features=features,
        feature_names=names,
        env_reward=state_r,
        action_reward=action_r,
        root=root,
        grid=grid,
        speeds=np.asarray(ego.target_speeds, dtype=np.float64),
        n_real=int(grid.size),
    )


def absorb_collisions(
    next_state: np.ndarray, available: np.ndarray, grid: np.ndarray, root: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``absorbing`` collision rule: (next_state, available, terminal) of a TTC lattice whose
    collision nodes (grid == 1) before the last step loop on themselves with IDLE only; the last
    step stays terminal. The root keeps its transitions (a decision is made there even when a
    collision is predicted within the first step)."""
    T = grid.shape[2]
    last = np.arange(grid.size) % T == T - 1
    absorb = (grid == 1).reshape(-1) & ~last
    absorb[root] = False
    nodes = np.flatnonzero(absorb)
    next_state = next_state.copy()
    available = available.copy()
    next_state[nodes, :] = nodes[:, None]
    available[nodes, :] = False
    available[nodes, IDLE] = True
    terminal = last | ((grid == 1).reshape(-1) & ~absorb)
    return next_state, available, terminal


def settings_lattice(env: Any, settings: HighwaySettings) -> TTCLattice:
    """:func:`build_lattice` with everything ``settings`` says (horizon, step, traffic, rules)."""
    return build_lattice(
        env,
        settings.horizon_s,
        time_quantization(env, settings),
        settings.traffic,
        settings.collisions,
        settings.lane_changes,
    )


# ---------------------------------------------------------------------- batches
def lattices_to_mdp(
    lattices: Sequence[TTCLattice], device: str | torch.device = "cpu", n_states: int | None = None
) -> TabularMDP:
    """A batched :class:`TabularMDP` of the lattices, padded to a common node count."""
    S = max(lat.n_states for lat in lattices) if n_states is None else int(n_states)
    pads = [lat.padded(S) for lat in lattices]
    return TabularMDP(
        torch.from_numpy(np.stack([p.next_state for p in pads])).to(device),
        available=torch.from_numpy(np.stack([p.available for p in pads])).to(device),
        terminal=torch.from_numpy(np.stack([p.terminal for p in pads])).to(device),
    )


def stack_features(lattices: Sequence[TTCLattice], n_states: int | None = None) -> np.ndarray:
    """float32 (B, S, F) node features, padded with zeros."""
    S = max(lat.n_states for lat in lattices) if n_states is None else int(n_states)
    return np.stack([lat.padded(S).features for lat in lattices])


def stack_rewards(lattices: Sequence[TTCLattice], n_states: int | None = None) -> np.ndarray:
    """float64 (B, S) env state rewards, padded with zeros."""
    S = max(lat.n_states for lat in lattices) if n_states is None else int(n_states)
    return np.stack([lat.padded(S).env_reward for lat in lattices])
