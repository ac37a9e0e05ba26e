"""The driver's estimation errors start stationary (issue 15 item 4): a unit Ornstein–Uhlenbeck
process that has run for long is N(0, 1), so the errors at t = 0 are drawn from N(0, 1), from the
driver's own random stream, not set to 0."""

from __future__ import annotations

import numpy as np

from phantomjam.config import load_scenario
from phantomjam.engine import initial_state, structure_of

NOISY = ["ego.human.gap_error_cv=0.1", "ego.human.closing_error_per_s=0.01"]


def _error(seed: int, overrides=NOISY) -> np.ndarray:
    sc = load_scenario(overrides=overrides, seed=seed)
    return np.asarray(initial_state(sc, structure_of(sc)).driver.error)


def test_same_seed_same_initial_errors_and_seeds_differ():
    np.testing.assert_array_equal(_error(7), _error(7))
    assert not np.array_equal(_error(7), _error(8))


def test_initial_errors_are_standard_normal_over_seeds():
    # 300 seeds × 2 errors = 600 draws of N(0, 1): the sample mean has SD 1/√600 = 0.041 and the
    # sample variance SD √(2/600) = 0.058; the bounds are five of those SDs, so a draw from the
    # stationary law fails them with probability < 1e-6 while zeros (the old start) or a
    # variance of 1/2 fail them for sure.
    draws = np.stack([_error(s) for s in range(300)])
    assert abs(draws.mean()) < 5 * 0.041
    assert abs(draws.var(ddof=1) - 1.0) < 5 * 0.058
    # the gap and closing-speed errors are independent draws
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < 5 / np.sqrt(300)


def test_without_estimation_errors_they_start_at_zero():
    np.testing.assert_array_equal(_error(7, overrides=[]), np.zeros(2))
