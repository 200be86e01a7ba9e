"""A brute-force dense reference: P[s, a, s'] built cell by cell from the documented rules, and
soft value iteration / visitations with plain float64 numpy loops.

It shares no code with :mod:`deep_irl.mdp` or :mod:`deep_irl.planning`, so agreement between the
two is evidence that the fast operators implement the rules. Also the dense baseline that
``scripts/bench_planner.py`` times (the style of tabular MaxEnt code such as imitation's MCE IRL).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class DenseMDP:
    """P (S, A, S) float64, available (S, A) bool, terminal (S,) bool, valid (S,) bool."""

    P: np.ndarray
    available: np.ndarray
    terminal: np.ndarray
    valid: np.ndarray


def grid_moves(connectivity: int) -> list[tuple[int, int]]:
    """Stay, the 4 orthogonal moves (up, right, down, left), then the diagonals."""
    moves = [(0, 0), (-1, 0), (0, 1), (1, 0), (0, -1)]
    if connectivity == 8:
        moves += [(-1, 1), (1, 1), (1, -1), (-1, -1)]
    return moves


def dense_grid(
    passable: np.ndarray,
    connectivity: int = 8,
    invalid: str = "mask",
    slip: float = 0.0,
    goals: np.ndarray | None = None,
) -> DenseMDP:
    """The dense model of one (H, W) map, built from the rules in docs/mdp.md."""
    passable = np.asarray(passable, dtype=bool)
    H, W = passable.shape
    S = H * W
    moves = grid_moves(connectivity)
    A = len(moves)

    def free(r: int, c: int) -> bool:
        return 0 <= r < H and 0 <= c < W and bool(passable[r, c])

    valid_move = np.zeros((S, A), dtype=bool)
    target = np.zeros((S, A), dtype=np.int64)
    for r in range(H):
        for c in range(W):
            s = r * W + c
            for a, (dr, dc) in enumerate(moves):
                ok = free(r, c) and free(r + dr, c + dc)
                if dr != 0 and dc != 0:
                    ok = ok and free(r + dr, c) and free(r, c + dc)
                valid_move[s, a] = ok
                target[s, a] = (r + dr) * W + (c + dc) if ok else s
    valid_state = passable.reshape(-1).copy()
    if invalid == "mask":
        available = valid_move.copy()
    else:
        available = np.repeat(valid_state[:, None], A, axis=1)
    P = np.zeros((S, A, S))
    for s in range(S):
        if not valid_state[s]:
            continue
        n = available[s].sum()
        for a in range(A):
            if not available[s, a]:
                continue
            P[s, a, target[s, a]] += 1.0 - slip
            for a2 in range(A):
                if available[s, a2]:
                    P[s, a, target[s, a2]] += slip / n
    terminal = np.zeros(S, dtype=bool) if goals is None else np.asarray(goals, dtype=bool).reshape(-1)
    return DenseMDP(P, available, terminal, valid_state)


def dense_tabular(
    next_state: np.ndarray,
    prob: np.ndarray | None = None,
    available: np.ndarray | None = None,
    terminal: np.ndarray | None = None,
) -> DenseMDP:
    """The dense model of one lattice given as a (S, A[, K]) next-state table."""
    nxt = np.asarray(next_state)
    if nxt.ndim == 2:
        nxt = nxt[..., None]
        prob = np.ones(nxt.shape)
    S, A, K = nxt.shape
    avail = np.ones((S, A), dtype=bool) if available is None else np.asarray(available, dtype=bool)
    term = np.zeros(S, dtype=bool) if terminal is None else np.asarray(terminal, dtype=bool)
    P = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            if avail[s, a] and not term[s]:
                for k in range(K):
                    P[s, a, nxt[s, a, k]] += prob[s, a, k]
    return DenseMDP(P, avail, term, np.ones(S, dtype=bool))


def _logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    m = np.max(x, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    return np.squeeze(m, axis) + np.log(np.sum(np.exp(x - m), axis=axis))


def dense_soft_vi(
    mdp: DenseMDP,
    reward: np.ndarray,
    horizon: int | None = None,
    gamma: float = 1.0,
    tol: float = 1e-12,
    max_iter: int = 1_000_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Soft VI with reward (S,) or (A, S). Returns V ((T+1, S) or (S,)) and log pi ((T, S, A) or (S, A)).

    Impassable states hold V = 0 and log pi = 0 for action 0; terminal states hold V = r_state
    (0 for state-action rewards).
    """
    S, A = mdp.available.shape
    r_sa = np.repeat(reward[:, None], A, 1) if reward.ndim == 1 else reward.T.copy()
    r_term = reward if reward.ndim == 1 else np.zeros(S)
    live = mdp.valid & ~mdp.terminal

    def backup(v_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.full((S, A), -np.inf)
        for s in range(S):
            for a in range(A):
                if live[s] and mdp.available[s, a]:
                    q[s, a] = r_sa[s, a] + gamma * mdp.P[s, a] @ v_next
        v = np.zeros(S)
        logpi = np.zeros((S, A))
        for s in range(S):
            if live[s]:
                v[s] = _logsumexp(q[s], 0)
                logpi[s] = q[s] - v[s]
            elif mdp.valid[s]:
                v[s] = r_term[s]
            if not live[s]:
                logpi[s] = -np.inf
                logpi[s, 0] = 0.0
        return v, logpi

    if horizon is not None:
        V = np.zeros((horizon + 1, S))
        LP = np.zeros((horizon, S, A))
        for t in range(horizon - 1, -1, -1):
            V[t], LP[t] = backup(V[t + 1])
        return V, LP
    v = np.zeros(S)
    for _ in range(max_iter):
        new, lp = backup(v)
        done = np.max(np.abs(new - v)) <= tol
        v = new
        if done:
            break
    _, lp = backup(v)
    return v, lp


def dense_visitation(
    mdp: DenseMDP,
    log_pi: np.ndarray,
    start: np.ndarray,
    horizon: int | None = None,
    gamma: float = 1.0,
    tol: float = 1e-14,
    start_by_time: dict[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """State (S,) and state-action (A, S) visitations; terminal mass counted once then removed."""
    S, A = mdp.available.shape
    live = (mdp.valid & ~mdp.terminal).astype(float)
    D = np.zeros(S)
    Dsa = np.zeros((S, A))
    d = start.astype(float).copy()
    t = 0
    while True:
        if start_by_time and t > 0 and t in start_by_time:
            d = d + start_by_time[t]
        D += d
        pi = np.exp(log_pi[t] if horizon is not None else log_pi)
        m = (d * live)[:, None] * pi
        Dsa += m
        t += 1
        if horizon is not None and t >= horizon:
            break
        d = gamma * np.einsum("sa,sap->p", m, mdp.P)
        if horizon is None and d.sum() < tol:
            break
    return D, Dsa.T


def mce_dense_baseline(
    P: np.ndarray, reward: np.ndarray, horizon: int, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon MCE planning + occupancy in the style of existing tabular MaxEnt code
    (imitation's ``mce_partition_fh`` / ``mce_occupancy_measures``): dense P (S, A, S), V, Q and
    pi stored for every step, float64 numpy. The benchmark's baseline; returns (V, D)."""
    from scipy.special import logsumexp

    S, A, _ = P.shape
    V = np.full((horizon, S), -np.inf)
    Q = np.zeros((horizon, S, A))
    Q[horizon - 1] = reward[:, None]
    V[horizon - 1] = logsumexp(Q[horizon - 1], axis=1)
    for t in reversed(range(horizon - 1)):
        Q[t] = reward[:, None] + P @ V[t + 1]
        V[t] = logsumexp(Q[t], axis=1)
    pi = np.exp(Q - V[:, :, None])
    D = np.zeros((horizon, S))
    D[0] = start
    for t in range(horizon - 1):
        for a in range(A):
            D[t + 1] += (D[t] * pi[t, :, a]) @ P[:, a, :]
    return V, D.sum(0)
