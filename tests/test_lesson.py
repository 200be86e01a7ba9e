"""The lesson's 3x3 lab with its three defects fixed (scripts/lesson_gridworld.py)."""

import lesson_gridworld as lab
import numpy as np


def test_lesson_gridworld_matches_expert_visitations():
    out = lab.train()
    assert out["max_abs_diff"] < 1e-3
    # The expert visitation is the lab's: sum_t gamma^t counts averaged over the two demos.
    expected = np.zeros(9)
    for demo in lab.DEMOS:
        for t, s in enumerate(demo):
            expected[s] += 0.5 * lab.GAMMA**t
    assert np.allclose(out["expert_visitation"], expected)
    # Both demonstrations start where they start: half the start mass in state 0, half in 1.
    assert abs(out["model_visitation"][0] - 0.5) < 1e-3


def test_the_original_lab_does_not_match_and_overflows():
    assert lab.original_lab_mismatch() > 0.1
    check = lab.overflow_check(1e3)
    assert not np.isfinite(check["naive_lab_value"])
    assert np.isfinite(check["log_space_value"])
