"""The lesson's 3x3 MaxEnt IRL lab (shared/lesson-irl-basics.txt, section 7), done right.

The lab's grid: 3x3, actions up/right/down/left (a move off the grid stays put), one-hot state
features (so the reward is theta[s]), demonstrations [0, 1, 2, 5, 8] and [1, 2, 5, 8], gamma 0.9.
The lab has three defects, each fixed here:

1. Its model visitation is multiplied by (1 - gamma) while the expert's is not, so the gradient
   mu_E - mu_theta never vanishes at a match. Here both are sum_t gamma^t counts.
2. Its model starts every path in state 0 while the second demonstration starts in state 1. Here
   the start distribution is the demonstrations' own: 1/2 in state 0, 1/2 in state 1.
3. Its ``log(sum(exp(Q)))`` overflows for large rewards. Here soft value iteration runs in log
   space (logsumexp), and the script checks a reward of 1e3.

Also, the lab plans an infinite discounted horizon for 5- and 4-state demonstrations. Here each
demonstration gets its own horizon: a finite horizon T = 5, the 4-state one entering at step 1.

Run: ``python scripts/lesson_gridworld.py`` (prints the learned reward and the visitation match).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from deep_irl.mdp import TabularMDP
from deep_irl.planning import Trajectories, expected_visitation, maxent_loss, soft_value_iteration

SIDE = 3
GAMMA = 0.9
DEMOS = [[0, 1, 2, 5, 8], [1, 2, 5, 8]]


def lesson_mdp() -> TabularMDP:
    """The lab's transition model (up, right, down, left; moves off the grid stay put)."""
    nxt = np.zeros((SIDE * SIDE, 4), dtype=np.int64)
    for s in range(SIDE * SIDE):
        r, c = divmod(s, SIDE)
        nxt[s] = [
            max(r - 1, 0) * SIDE + c,
            r * SIDE + min(c + 1, SIDE - 1),
            min(r + 1, SIDE - 1) * SIDE + c,
            r * SIDE + max(c - 1, 0),
        ]
    return TabularMDP(torch.from_numpy(nxt))


def original_lab_mismatch(iterations: int = 50, alpha: float = 0.5) -> float:
    """Run the lab's own algorithm (its three defects included) and return max |D_model - D_E|
    in the lab's own units, for the record."""
    mdp = lesson_mdp()
    P = np.zeros((9, 4, 9))
    nxt = mdp.next_state[0, :, :, 0].numpy()
    for s in range(9):
        for a in range(4):
            P[s, a, nxt[s, a]] = 1.0
    mu_e = np.zeros(9)
    for traj in DEMOS:
        for t, s in enumerate(traj):
            mu_e[s] += GAMMA**t
    mu_e /= len(DEMOS)
    theta = np.zeros(9)
    start = np.zeros(9)
    start[0] = 1.0
    mu = np.zeros(9)
    for _ in range(iterations):
        v = np.zeros(9)
        for _ in range(50):
            q = theta[:, None] + GAMMA * P @ v
            v = np.log(np.exp(q).sum(1) + 1e-8)
        q = theta[:, None] + GAMMA * P @ v
        pi = np.exp(q - v[:, None])
        pi /= pi.sum(1, keepdims=True)
        d, mu = start.copy(), np.zeros(9)
        for t in range(20):
            mu += GAMMA**t * d
            d = np.einsum("s,sa,sap->p", d, pi, P)
        mu *= 1.0 - GAMMA
        theta += alpha * (mu_e - mu)
    return float(np.abs(mu - mu_e).max())


def train(iterations: int = 3000, lr: float = 0.05, dtype: torch.dtype = torch.float64) -> dict:
    """MaxEnt IRL with the three fixes; returns the learned reward and both visitations."""
    mdp = lesson_mdp()
    demos = Trajectories.from_lists(DEMOS)
    horizon = demos.max_length  # 5: each demonstration enters at step T - L
    starts = demos.starts(mdp, horizon)
    expert = demos.visitation(mdp, gamma=GAMMA, dtype=dtype)
    theta = torch.zeros(1, 9, dtype=dtype, requires_grad=True)
    opt = torch.optim.Adam([theta], lr=lr)
    for _ in range(iterations):
        opt.zero_grad()
        loss = maxent_loss(mdp, theta, expert, starts, horizon=horizon, gamma=GAMMA)
        loss.backward()
        opt.step()
    with torch.no_grad():
        plan = soft_value_iteration(mdp, theta, horizon=horizon, gamma=GAMMA)
        model = expected_visitation(plan, starts)
    return {
        "theta": theta.detach()[0].numpy(),
        "expert_visitation": expert[0].numpy(),
        "model_visitation": model[0].numpy(),
        "max_abs_diff": float((model - expert).abs().max()),
        "loss": float(loss.detach()),
    }


def overflow_check(scale: float = 1e3) -> dict:
    """The lab's log(sum(exp(Q))) against logsumexp for a reward of ``scale`` per state."""
    mdp = lesson_mdp()
    reward = torch.full((1, 9), scale, dtype=torch.float64)
    with np.errstate(over="ignore"):
        naive = float(np.log(np.exp(np.full(4, scale)).sum()))
    plan = soft_value_iteration(mdp, reward, horizon=5, gamma=GAMMA)
    return {"naive_lab_value": naive, "log_space_value": float(plan.values[0, 0, 0])}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=3000)
    parser.add_argument("--lr", type=float, default=0.05)
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    out = train(args.iterations, args.lr)
    out["original_lab_max_abs_diff"] = original_lab_mismatch()
    out.update(overflow_check())
    np.set_printoptions(precision=4, suppress=True)
    print("learned reward theta (3x3):")
    print(out["theta"].reshape(SIDE, SIDE))
    print("expert visitation (sum_t gamma^t counts, mean over demos):")
    print(out["expert_visitation"].reshape(SIDE, SIDE))
    print("model visitation:")
    print(out["model_visitation"].reshape(SIDE, SIDE))
    print(
        f"max |model - expert| = {out['max_abs_diff']:.2e}   (the original lab: "
        f"{out['original_lab_max_abs_diff']:.3f})"
    )
    print(
        f"reward 1e3: lab's log(sum(exp(Q))) = {out['naive_lab_value']}, "
        f"log-space V_0 = {out['log_space_value']:.1f}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}, f, indent=2
            )
    return out


if __name__ == "__main__":
    main()
